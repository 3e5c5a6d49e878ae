"""The live view: a Foxglove WebSocket server (server.py) that the log writer feeds
(hil/log/livefeed.py). Imports nothing else of hil: it serves whatever channels it is given."""
