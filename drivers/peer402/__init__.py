"""A CiA 402 drive on the `canopen` package's responder side (`canopen.LocalNode`), for
testing the bridge's master against a CANopen stack the project did not write.

canopen provides the object dictionary (configs/sr800-drive.eds), the SDO server, the NMT
slave with its heartbeat producer, the PDO maps and the EMCY producer; written here are only
the power state machine (profile.py: the profile spelled a third time, so that a misreading
shared by the master's drivers/cia402.py and the emulator's power.py has a third reader) and
the coupling of two such nodes to the SR-800 plant (drive.py). serve.py runs them on a bus.
"""
