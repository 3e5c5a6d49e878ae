"""What a run writes: the cycle record (record.py), the log's channels with their schemas,
packers and decoders (channels.py), the shared-memory ring, the Logger protocol the loop is
written against (interface.py), the loop's side of logging (logger.py), the writer process
(writer.py) and MCAP I/O (mcapio.py). Imports neither runtime/ nor offline/."""
