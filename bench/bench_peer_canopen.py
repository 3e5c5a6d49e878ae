"""The peer: the same control cycle written the way a user would with the `canopen` package,
against the same emulator, side by side with this bridge's loop in real-time pacing.

    .venv/bin/python -m bench.bench_peer_canopen [--seconds S]

The peer (`CanopenPeer`): `canopen.Network` over a python-can bus `sr800sim` (the embedded
emulator, exactly the bus `hil run` uses), two `RemoteNode`s with empty object
dictionaries configured over SDO (CST mode, period, max torque), NMT start, the master
heartbeat with `network.send_periodic`, canopen's `SyncProducer` at 1 ms (a python-can
cyclic-send thread), and `network.subscribe` callbacks on the two TPDO1s (called from
python-can's Notifier thread): when both encoder frames of a cycle are in, the callback
decodes them, runs the same reference + controller (make_controller: DTSMNAC by default),
clamps and slew-limits with the bridge's TorqueShaper, and sends both RPDO1s with
`network.send_message`. The CiA 402 enable sequence runs in the same callback from the
statusword. No safety checks, no logging: the minimum a user would write.

The bridge: `hil.runtime.loop.ControlLoop` in `loop.pacing=realtime` (absolute deadlines, sleep + spin)
with logging on, built and brought up as `hil run` does it (hil.runtime.run).

SYNC-to-torque latency is measured identically for both: the bus's `send` is wrapped (on
the instance) and stamps every SYNC and RPDO1 with time.perf_counter_ns(); latency =
second RPDO1 after a SYNC minus that SYNC; a SYNC with no RPDO pair before the next SYNC
is a missed cycle. Both run with the default real-time setup (SCHED_FIFO 80, mlockall,
pinned to CPU 1, GC frozen; threads created afterwards inherit the policy) and, as a
second pair, without it (SCHED_OTHER, no pinning).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import struct
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import configs  # noqa: E402
from bench.bench_cycle import assembled, bench_config, bring_up_and_run, pct  # noqa: E402
from controller.base import Samples  # noqa: E402
from controller.factory import make_controller  # noqa: E402
from controller.trajectory import JointReference  # noqa: E402
from drivers import cia402, protocol  # noqa: E402
from drivers.bus import open_bus  # noqa: E402
from drivers.protocol import JointScaling  # noqa: E402
from hil.runtime.safety import TorqueShaper  # noqa: E402

_TPDO = struct.Struct("<HiH")  # statusword u16, position i32, torque i16 (read as u16 here, unused)
_RPDO = struct.Struct("<Hh")
RT_OFF = [
    "realtime.sched_fifo=false",
    "realtime.mlockall=false",
    "realtime.cpu=null",
    "realtime.gc_freeze=false",
]


class SendStamps:
    """Wraps bus.send on the instance: (perf_counter_ns, id) of every SYNC and RPDO1 sent."""

    def __init__(self, bus, sync_id: int, rpdo_ids: tuple[int, ...], capacity: int) -> None:
        self.t = np.zeros(capacity, np.int64)
        self.ids = np.zeros(capacity, np.int32)
        self.n = 0
        self.on = False
        send = bus.send
        clock = time.perf_counter_ns
        watch = {sync_id, *rpdo_ids}
        t, ids = self.t, self.ids
        lock = threading.Lock()

        def stamped(msg, timeout=None):
            if self.on and msg.arbitration_id in watch:
                now = clock()
                with lock:
                    i = self.n
                    if i < capacity:
                        t[i], ids[i] = now, msg.arbitration_id
                        self.n = i + 1
            return send(msg, timeout)

        bus.send = stamped

    def latencies(self, sync_id: int, n_rpdo: int = 2) -> dict:
        """Per SYNC: µs to its n-th RPDO1 (before the next SYNC); missed = SYNCs without it."""
        t, ids = self.t[: self.n], self.ids[: self.n]
        lat, syncs, missed = [], 0, 0
        t_sync, got = None, 0
        for ti, i in zip(t.tolist(), ids.tolist(), strict=False):
            if i == sync_id:
                if t_sync is not None and got < n_rpdo:
                    missed += 1
                t_sync, got = ti, 0
                syncs += 1
            elif t_sync is not None:
                got += 1
                if got == n_rpdo:
                    lat.append(ti - t_sync)
        sync_t = t[ids == sync_id]
        period = np.diff(sync_t) / 1e3 if len(sync_t) > 1 else np.zeros(0)
        lat_us = np.asarray(lat, float) / 1e3
        return {
            "syncs": syncs,
            "missed": missed,
            "latency_us": pct(lat_us),
            "latency_mean_us": float(lat_us.mean()) if len(lat_us) else float("nan"),
            "sync_period_us": pct(period),
            "sync_period_std_us": float(period.std()) if len(period) else float("nan"),
        }


class CanopenPeer:
    """A 1 kHz torque loop on the `canopen` package (see the module docstring)."""

    def __init__(self, config: configs.Config, bus) -> None:
        import canopen

        self.config = config
        self.network = canopen.Network(bus)
        self.nodes = [
            self.network.add_node(canopen.RemoteNode(n, canopen.ObjectDictionary()))
            for n in config.protocol.nodes
        ]
        self.ids = protocol.ProtocolIds.from_config(config.protocol)
        self.scaling = [JointScaling.from_config(j) for j in config.joints]
        self.shaper = TorqueShaper(config.safety.torque_limit_nm, config.safety.torque_slew_nm_per_cycle)
        self.controller = make_controller(config)
        self.reference = JointReference.of(config)
        self.period = config.loop.period_s
        self.q = np.zeros(2)
        self.samples = Samples()  # this peer has no glitch gate: every sample counts as fresh
        self.refs = np.zeros((3, 2))   # q_ref(k), q_ref(k+1), the Cartesian reference: fill's rows
        self.q_ref, self.q_ref_next, self.xy = self.refs
        self.tau_sent = np.zeros(2)
        self.pos = [0, 0]
        self.sw = [0, 0]
        self.fresh = [False, False]
        self.k = -1
        self.cycles = 0
        self.enabled = False
        self.lock = threading.Lock()
        self.rpdo_ids = tuple(self.ids.rpdo1(n) for n in self.ids.nodes)
        self.tpdo_ids = tuple(self.ids.tpdo1(n) for n in self.ids.nodes)

    def _map_pdos(self, node) -> None:
        """CiA 301's mapping sequence, as the bridge does it: the emulated drives power up
        with another layout (emulator.*_map)."""
        proto = self.config.protocol
        for comm, mapping, cob, entries in ((0x1400, 0x1600, self.ids.rpdo1(node.id), proto.rpdo1_map),
                                            (0x1800, 0x1A00, self.ids.tpdo1(node.id), proto.tpdo1_map)):
            node.sdo.download(comm, 1, struct.pack("<I", cob | protocol.PDO_INVALID))
            node.sdo.download(mapping, 0, b"\0")
            for sub, entry in enumerate(entries, 1):
                node.sdo.download(mapping, sub, struct.pack("<I", entry))
            node.sdo.download(mapping, 0, bytes((len(entries),)))
            node.sdo.download(comm, 1, struct.pack("<I", cob))

    def start(self) -> None:
        net = self.network
        net.connect()
        for node in self.nodes:
            node.sdo.RESPONSE_TIMEOUT = 1.0
        for node, joint in zip(self.nodes, self.config.joints, strict=False):
            node.sdo.download(0x6060, 0, struct.pack("<b", cia402.MODE_CST))
            node.sdo.download(0x1006, 0, struct.pack("<I", round(self.period * 1e6)))
            node.sdo.download(0x6072, 0, struct.pack("<H", joint.max_torque_permille))
            self._map_pdos(node)
        for i, cob in enumerate(self.tpdo_ids):
            net.subscribe(cob, self._make_callback(i))
        master = self.ids.heartbeat(self.ids.master_node_id)
        self._hb = net.send_periodic(
            master, bytes([protocol.HB_OPERATIONAL]), self.config.protocol.master_heartbeat_ms * 1e-3
        )
        net.nmt.send_command(0x01)  # start all
        net.sync.start(self.period)

    def _make_callback(self, i: int):
        def on_tpdo(cob_id, data, timestamp):
            sw, pos, _ = _TPDO.unpack_from(bytes(data))
            with self.lock:
                self.sw[i], self.pos[i] = sw, pos
                self.fresh[i] = True
                if self.fresh[0] and self.fresh[1]:
                    self.fresh[0] = self.fresh[1] = False
                    self._cycle()

        return on_tpdo

    def _cycle(self) -> None:
        sc0, sc1 = self.scaling
        q = self.q
        q[0], q[1] = sc0.counts_to_rad(self.pos[0]), sc1.counts_to_rad(self.pos[1])
        if not self.enabled:  # CiA 402 enable sequence from the statusword, zero torque
            states = [cia402.state_of(s) for s in self.sw]
            if all(s is cia402.OPERATION_ENABLED for s in states):
                self.enabled = True
                self.controller.reset(q)
                self.reference.start(q)
                self.k = -1
            else:
                ready, on = cia402.READY_TO_SWITCH_ON, cia402.SWITCHED_ON  # both drives alike
                cw = {(ready, ready): cia402.CW_SWITCH_ON,
                      (on, on): cia402.CW_ENABLE_OPERATION}.get(tuple(states), cia402.CW_SHUTDOWN)
                self._send(cw, 0, 0)
                return
        self.k += 1
        self.reference.fill(self.k, self.refs)
        tau = self.controller.step(q, self.q_ref, self.q_ref_next, self.tau_sent, self.samples)
        out0 = self.shaper.shape(float(tau[0]), self.tau_sent[0], 0)
        out1 = self.shaper.shape(float(tau[1]), self.tau_sent[1], 1)
        u0, u1 = sc0.nm_to_units(out0), sc1.nm_to_units(out1)
        self.tau_sent[0], self.tau_sent[1] = sc0.units_to_nm(u0), sc1.units_to_nm(u1)
        self._send(cia402.CW_ENABLE_OPERATION, u0, u1)
        self.cycles += 1

    def _send(self, cw: int, u0: int, u1: int) -> None:
        self.network.send_message(self.rpdo_ids[0], _RPDO.pack(cw, u0))
        self.network.send_message(self.rpdo_ids[1], _RPDO.pack(cw, u1))

    def stop(self) -> None:
        net = self.network
        with contextlib.suppress(Exception):
            net.sync.stop()
        with self.lock:
            self.enabled = True  # keep the callback from re-enabling
            self._send(cia402.CW_DISABLE_VOLTAGE, 0, 0)
        with contextlib.suppress(Exception):
            self._hb.stop()
        net.disconnect()


def run_peer(seconds: float, rt: bool) -> dict:
    from hil.runtime.rtsetup import apply_realtime, restore_realtime

    cfg = bench_config(() if rt else RT_OFF, **{"loop.pacing": "realtime"})
    bus = open_bus(cfg, role="master")
    peer = CanopenPeer(cfg, bus)
    stamps = SendStamps(bus, peer.ids.sync_id, peer.rpdo_ids, int(seconds * 3000) + 10000)
    report = apply_realtime(cfg.realtime)  # before any thread starts: the threads inherit it
    try:
        peer.start()
        t_wait = time.monotonic() + 3.0
        while not peer.enabled and time.monotonic() < t_wait:
            time.sleep(0.01)
        if not peer.enabled:
            raise RuntimeError("canopen peer: drives did not reach operation enabled")
        stamps.on = True
        time.sleep(seconds)
        stamps.on = False
        cycles = peer.cycles
        peer.stop()
    finally:
        restore_realtime(report)
        with contextlib.suppress(Exception):
            bus.shutdown()
    out = stamps.latencies(peer.ids.sync_id)
    faults = [d.statusword for d in bus.emulator.drives] if hasattr(bus, "emulator") else []
    out.update(
        {
            "control_cycles": cycles,
            "rt": report.as_dict(),
            "drive_statuswords_at_end": faults,
            "emcy": int(bus.emulator.stats.get("emcy", 0)) if hasattr(bus, "emulator") else 0,
        }
    )
    return out


def run_bridge(seconds: float, rt: bool, tmp: Path) -> dict:
    from hil.runtime.rtsetup import apply_realtime, restore_realtime

    cfg = bench_config(() if rt else RT_OFF, **{"loop.pacing": "realtime", "loop.duration_s": seconds})
    report = apply_realtime(cfg.realtime)
    try:
        with assembled(cfg, tmp / f"peer-bridge-{int(rt)}.mcap") as (bridge, logger, bus):
            ids = bridge.hardware.ids
            rpdo = tuple(ids.rpdo1(n) for n in ids.nodes)
            stamps = SendStamps(bus, ids.sync_id, rpdo, int(seconds * 3000) + 10000)
            wait = bridge.pacer.wait

            def first_wait():  # stamp control cycles only, not the bring-up
                stamps.on = True
                return wait()

            bridge.pacer.wait = first_wait
            try:
                stats = bring_up_and_run(cfg, bridge, logger)
            finally:
                stamps.on = False
    finally:
        restore_realtime(report)
    out = stamps.latencies(ids.sync_id)
    out.update(
        {
            "control_cycles": stats.cycles,
            "overruns": stats.overruns,
            "rt": report.as_dict(),
            "trip": None if stats.trip is None else stats.trip.kind,
        }
    )
    return out


def measure(seconds: float = 20.0) -> dict:
    import tempfile

    res = {"seconds": seconds}
    with tempfile.TemporaryDirectory() as d:
        for rt in (True, False):
            key = "rt" if rt else "nort"
            res[f"bridge_{key}"] = run_bridge(seconds, rt, Path(d))
            res[f"peer_{key}"] = run_peer(seconds, rt)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    print(json.dumps(measure(args.seconds), indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
