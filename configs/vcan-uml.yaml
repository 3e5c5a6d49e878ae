# Inside User-Mode Linux (`hil vcan --uml -- CMD`, or the launcher's fallback where the kernel
# has no CAN) a cycle costs milliseconds of wall time: slow system calls, one CPU for the
# bridge and the emulator, a host that may be busy. `hil run`, `hil emulate` and `hil doctor`
# lay these keys over the configuration there by themselves (they see HIL_VCAN=uml) on a bus
# other than the embedded emulator, before any --set of yours, and say so on stderr.
# Robot time is unchanged: the trips that count cycles still come after the same cycles.
loop:
  recv_timeout_s: 1.0          # wait up to 1 s of wall time for a cycle's encoder frames
  startup_timeout_s: 60.0      # bring-up (NMT, SDO, enable) at UML's speed
  overruns_trip: 2000000000    # realtime: UML cannot keep a 1 ms deadline; count overruns, do not stop at them
protocol:
  consumer_heartbeat_ms: 5000  # the drives' watch on the bridge's heartbeat
  heartbeat_timeout_ms: 10000  # the bridge's watch on the drives' heartbeats
