"""drivers/sr800sim/steady.py: the emulator's steady SYNC compiled gives the frames the Python
path gives, frame for frame (stamp, id, flags, data), through every way out of the steady state
and back: each injected fault, SDO and NMT during operation, controlwords that leave operation
enabled, missed RPDOs, the master's heartbeat lost, payload and gripper events, wall-clock
ticks. Each scenario runs twice on one script of master frames, once with HIL_EMULATOR=python."""

from __future__ import annotations

import os
from collections.abc import Callable

import can
import pytest
from design_map import design_mapped
from emulator_frames import SYNC, msg, ready, rpdos
from hypothesis import given, settings
from hypothesis import strategies as st

from configs import Config
from drivers import cia402, protocol
from drivers.sr800sim import steady
from drivers.sr800sim.drive import Drive
from drivers.sr800sim.emulator import Emulator
from numeric.pick_place import Schedule

HEARTBEAT = msg(0x77F, b"\x05")   # the master's (node 127)
Script = Callable[[Emulator, int], None]


def cycles(n: int, torque: Callable[[int], tuple[int, int]] = lambda k: (40 * (k % 7) - 100, 300 - k),
           heartbeat_every: int = 20) -> Script:
    """n steady cycles: SYNC, both RPDO1 (enable operation, varying torque), the master's heartbeat."""
    def play(emu: Emulator, k0: int) -> None:
        for k in range(k0, k0 + n):
            emu.receive(SYNC)
            rpdos(emu, cia402.CW_ENABLE_OPERATION, torque(k))
            if k % heartbeat_every == 0:
                emu.receive(HEARTBEAT)
    return play


def frames_of(cfg: Config, script: list[Script], monkeypatch: pytest.MonkeyPatch,
              python_path: bool) -> tuple[list[tuple], dict, list[float], int]:
    """Every frame the emulator put out (in order, with its stamp), its report, the plant's
    state and how many SYNCs the compiled cycle did."""
    if python_path:
        monkeypatch.setenv(steady.ENV, "python")
    else:
        monkeypatch.delenv(steady.ENV, raising=False)
    compiled = 0
    real = steady._steady_sync

    def counted(*args: object) -> tuple:
        nonlocal compiled
        result = real(*args)
        compiled += result[0] >= 0
        return result

    monkeypatch.setattr(steady, "_steady_sync", counted)
    emu = Emulator(cfg)
    ready(emu)
    out = []
    receive = emu.receive

    def recording(m: object) -> None:
        receive(m)
        while emu.outbox:
            f = emu.outbox.popleft()
            out.append((f.timestamp, f.arbitration_id, f.is_error_frame, f.dlc, bytes(f.data)))

    emu.receive = recording  # type: ignore[method-assign]
    for step in script:
        step(emu, emu.k)
    for held in sorted(emu.held):
        out.append(("held", held[0], held[2].arbitration_id, bytes(held[2].data)))
    return out, emu.report(), emu.plant.x.tolist() + [emu.plant.t], compiled


def same_both_ways(cfg: Config, script: list[Script], monkeypatch: pytest.MonkeyPatch,
                   compiled_at_least: int = 1) -> list[tuple]:
    fast = frames_of(cfg, script, monkeypatch, False)
    slow = frames_of(cfg, script, monkeypatch, True)
    assert slow[3] == 0
    assert fast[3] >= compiled_at_least
    assert fast[0] == slow[0]
    assert fast[1] == slow[1]
    assert fast[2] == slow[2]
    return fast[0]


def sdo(node: int, request: bytes) -> Script:
    return lambda emu, k: emu.receive(msg(0x600 + node, request))


def nmt(command: int, node: int = 0) -> Script:
    return lambda emu, k: emu.receive(msg(0x000, protocol.encode_nmt(command, node)))


def controlwords(*words: int, torque: tuple[int, int] = (20, -20)) -> Script:
    def play(emu: Emulator, k: int) -> None:
        for cw in words:
            emu.receive(SYNC)
            rpdos(emu, cw, torque)
    return play


def test_a_steady_run_is_compiled_and_its_frames_are_the_python_paths(monkeypatch):
    frames = same_both_ways(design_mapped(), [cycles(400)], monkeypatch, compiled_at_least=399)
    assert {cob for _, cob, *_ in frames} >= {0x181, 0x182, 0x701, 0x702}


@pytest.mark.parametrize("words", [
    (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION),           # leave and come back
    (cia402.CW_ENABLE_OPERATION | 0x100, cia402.CW_ENABLE_OPERATION),                # halt bit: state kept
    (cia402.CW_QUICK_STOP, cia402.CW_DISABLE_VOLTAGE, cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON,
     cia402.CW_ENABLE_OPERATION),
    (cia402.CW_ENABLE_OPERATION | cia402.CW_FAULT_RESET, cia402.CW_ENABLE_OPERATION),  # a reset edge in OE
    (cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION),                                 # disable operation
], ids=["shutdown", "halt", "quick_stop", "fault_reset_edge", "disable_operation"])
def test_controlwords_leaving_operation_enabled_and_back(monkeypatch, words):
    same_both_ways(design_mapped(), [cycles(30), controlwords(*words), cycles(30)], monkeypatch,
                   compiled_at_least=55)


@pytest.mark.parametrize("request_", [
    protocol.encode_sdo_upload(0x6064, 0),                                 # position, read mid-run
    protocol.encode_sdo_upload(0x6077, 0),
    protocol.encode_sdo_download(0x6071, 0, (900).to_bytes(2, "little")),  # target torque by SDO
    protocol.encode_sdo_download(0x6072, 0, (30).to_bytes(2, "little")),   # max torque: the limit bit
    protocol.encode_sdo_download(0x1017, 0, (7).to_bytes(2, "little")),    # heartbeat producer time
    protocol.encode_sdo_download(0x1016, 1, ((127 << 16) | 5).to_bytes(4, "little")),  # consumer: 5 ms
    protocol.encode_sdo_download(0x6040, 0, (cia402.CW_SHUTDOWN).to_bytes(2, "little")),
    protocol.encode_sdo_download(0x1800, 1, (0x80000181).to_bytes(4, "little")),  # TPDO1 off
], ids=["position", "torque_actual", "target_torque", "max_torque", "producer", "consumer",
        "controlword", "tpdo_off"])
def test_an_sdo_during_operation(monkeypatch, request_):
    same_both_ways(design_mapped(), [cycles(25), sdo(1, request_), cycles(40)], monkeypatch,
                   compiled_at_least=25)


@pytest.mark.parametrize("command", [protocol.NMT_PRE_OPERATIONAL, protocol.NMT_STOP,
                                     protocol.NMT_RESET_COMMUNICATION, protocol.NMT_RESET_NODE])
def test_an_nmt_command_during_operation(monkeypatch, command):
    back = [nmt(protocol.NMT_START), controlwords(cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON,
                                                  cia402.CW_ENABLE_OPERATION)]
    same_both_ways(design_mapped(), [cycles(25), nmt(command, 2), cycles(10), *back, cycles(25)],
                   monkeypatch, compiled_at_least=40 if command != protocol.NMT_RESET_NODE else 25)


def test_missed_rpdos_within_and_past_the_loss_count(monkeypatch):
    def missing(n: int) -> Script:
        def play(emu: Emulator, k: int) -> None:
            for _ in range(n):
                emu.receive(SYNC)
                emu.receive(msg(0x201, protocol.encode_rpdo1(cia402.CW_ENABLE_OPERATION, 10)))
        return play
    loss = design_mapped().protocol.rpdo_loss_syncs
    script = [cycles(20), missing(loss - 1), cycles(20), missing(loss + 2), cycles(20)]
    same_both_ways(design_mapped(), script, monkeypatch, compiled_at_least=40 + loss - 1)


def test_a_malformed_rpdo_and_a_heartbeat_lost(monkeypatch):
    def short_rpdo(emu: Emulator, k: int) -> None:
        emu.receive(SYNC)
        emu.receive(msg(0x201, b"\x0f\x00"))
        rpdos(emu, cia402.CW_ENABLE_OPERATION, (5, 5))
    same_both_ways(design_mapped(), [cycles(20), short_rpdo, cycles(100, heartbeat_every=1000), cycles(20)],
                   monkeypatch, compiled_at_least=60)


def test_the_limit_bit_and_torques_beyond_the_range(monkeypatch):
    extremes = cycles(60, torque=lambda k: ((-0x8000, 0x7FFF, 0, 999, -1000, 1001)[k % 6], 1500 - 50 * k))
    same_both_ways(design_mapped(), [extremes], monkeypatch, compiled_at_least=60)


@pytest.mark.parametrize("faults", [
    {"drive_fault_at_s": 0.05}, {"drive_fault_at_s": 0.05, "node": 2}, {"silence_at_s": 0.04, "node": 1},
    {"silence_at_s": 0.04}, {"error_frame_rate": 0.05}, {"drop_rate": 0.05}, {"malformed_rate": 0.05},
    {"encoder_glitch_rate": 0.05}, {"delay_us": 300.0, "jitter_us": 200.0},
], ids=lambda f: "-".join(f))
def test_each_injected_fault(monkeypatch, faults):
    cfg = design_mapped({"faults": faults})
    cyclic = "drive_fault_at_s" in faults or "silence_at_s" in faults
    same_both_ways(cfg, [cycles(120)], monkeypatch, compiled_at_least=30 if cyclic else 0)


def test_encoder_noise_stays_on_the_python_path_with_its_stream(monkeypatch):
    same_both_ways(design_mapped({"plant": {"encoder_noise_counts": 2.0}}), [cycles(100)], monkeypatch,
                   compiled_at_least=0)


@pytest.mark.parametrize("plant", [
    {"payload_change": [{"at_s": 0.0305, "payload_kg": 3.0}, {"at_s": 0.09, "payload_kg": 0.5}]},
    {"disturbance": [{"joint": 1, "kind": "pulse", "start_s": 0.02, "duration_s": 0.03, "amplitude_nm": 5.0},
                     {"joint": 2, "kind": "sine", "start_s": 0.01, "amplitude_nm": 2.0, "freq_hz": 30.0}]},
], ids=["payload_change", "disturbance"])
def test_plant_events_and_disturbances(monkeypatch, plant):
    same_both_ways(design_mapped({"plant": plant}), [cycles(150)], monkeypatch, compiled_at_least=140)


def test_the_gripper_of_pick_place(monkeypatch):
    cfg = design_mapped({"trajectory": {"kind": "pick_place", "period_s": 1.0, "approach_s": 0.1,
                                        "pick_place": {"dwell_s": 0.1, "grip_s": 0.05, "max_speed_m_s": 10.0,
                                                       "max_accel_m_s2": 100.0}}})
    assert [at for at, _ in map(Schedule.of(cfg.trajectory).grip, range(2))] == [1.05, 1.55]
    same_both_ways(cfg, [cycles(1700)], monkeypatch, compiled_at_least=1600)


def test_ticks_without_sync_and_reading_the_drives_mid_run(monkeypatch):
    def wall(emu: Emulator, k: int) -> None:
        emu.supervise_wallclock(10.0)
        emu.supervise_wallclock(10.0 + emu.free_run_after_s + 0.004)   # a dead master: ticks

    def look(emu: Emulator, k: int) -> None:
        assert all(d.position != 0 for d in emu.drives)

    same_both_ways(design_mapped(), [cycles(30), look, cycles(30), wall, cycles(30)], monkeypatch,
                   compiled_at_least=60)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["steady", "skip", "cw", "heartbeat", "sdo", "torque"]),
                          st.integers(-0x8000, 0x7FFF),
                          st.sampled_from([0x0F, 0x07, 0x06, 0x8F, 0x10F, 0x02, 0x00])),
                min_size=1, max_size=60))
def test_any_master_gives_the_same_frames_on_both_paths(actions):
    """Whatever the master sends in whatever order, the compiled cycle changes no frame."""
    def play(emu: Emulator, k: int) -> None:
        for what, value, cw in actions:
            emu.receive(SYNC)
            if what == "skip":
                continue
            if what == "heartbeat":
                emu.receive(HEARTBEAT)
            if what == "sdo":
                emu.receive(msg(0x602, protocol.encode_sdo_upload(0x6064, 0)))
            rpdos(emu, cw if what == "cw" else cia402.CW_ENABLE_OPERATION,
                  (value, -value - 1) if what == "torque" else (value // 8, value // 16))

    with pytest.MonkeyPatch.context() as monkeypatch:
        same_both_ways(design_mapped(), [cycles(5), play, cycles(5)], monkeypatch, compiled_at_least=5)


def test_a_drive_held_across_syncs_reads_what_the_python_path_shows(monkeypatch):
    """Its time, encoder latch, torques and statusword are written back after every SYNC."""
    held = []
    for python_path in (False, True):
        if python_path:
            monkeypatch.setenv(steady.ENV, "python")
        else:
            monkeypatch.delenv(steady.ENV, raising=False)
        emu = Emulator(design_mapped())
        ready(emu)
        drives, seen = emu.drives, []
        for k in range(60):
            emu.receive(SYNC)
            seen.append([(d.now_us, d.position, d.velocity, d.target_torque, d.torque_actual, d.torque_nm,
                          d.statusword) for d in drives])
            rpdos(emu, cia402.CW_ENABLE_OPERATION, (3000 if k % 9 == 0 else 40 * k, -25 * k))
            emu.receive(HEARTBEAT)
        held.append(seen)
    assert held[0] == held[1]
    assert any(sw & 0x0800 for row in held[0] for *_, sw in row)   # the limit bit: 3000 > 2500 ‰


def test_rpdo1_reception_into_the_arrays_and_every_other_frame_as_before(monkeypatch):
    """While the compiled cycle runs, a mapped RPDO1 of its size goes into its arrays (the last
    one before a SYNC wins); one of another length, an extended or remote frame on its id, an
    unmapped id, one pending when an SDO or report() hands the drives back: today's path."""
    def odd_frames(emu: Emulator, k: int) -> None:
        for j in range(12):
            emu.receive(SYNC)
            emu.receive(msg(0x201, protocol.encode_rpdo1(cia402.CW_ENABLE_OPERATION, 700)))  # overwritten
            rpdos(emu, cia402.CW_ENABLE_OPERATION, (-30 * j, 25 * j))
            emu.receive((msg(0x201, b"\x0f\x00\x01"), msg(0x203, protocol.encode_rpdo1(0, 9)),
                         can.Message(arbitration_id=0x202, data=bytes(4), is_extended_id=True),
                         can.Message(arbitration_id=0x201, is_remote_frame=True, is_extended_id=False),
                         msg(0x601, protocol.encode_sdo_upload(0x6077, 0)), HEARTBEAT)[j % 6])
            if j % 4 == 3:
                emu.report()

    same_both_ways(design_mapped(), [cycles(10), odd_frames, cycles(10)], monkeypatch, compiled_at_least=25)


def test_a_drive_written_while_held_is_handed_back(monkeypatch):
    """Writing a cyclic value of a drive the compiled cycle holds hands it back first: the next
    SYNC acts on the value written, as on the Python path."""
    def write(emu: Emulator, k: int) -> None:
        d = drives[0]
        assert type(d) is (Drive if steady.ENV in os.environ else steady.HeldDrive)
        d.target_torque = 1234
        assert type(d) is Drive and d.target_torque == 1234

    drives: list[Drive] = []

    def hold(emu: Emulator, k: int) -> None:
        drives[:] = emu.drives

    def no_rpdo(emu: Emulator, k: int) -> None:
        emu.receive(SYNC)

    same_both_ways(design_mapped(), [hold, cycles(10), write, no_rpdo, cycles(10)], monkeypatch,
                   compiled_at_least=15)


def test_the_frames_of_the_compiled_cycle_are_what_can_message_makes():
    """Every field of every frame out of a steady run is what can.Message(...) gives."""
    emu = Emulator(design_mapped())
    ready(emu)
    emu.outbox.clear()
    out = []
    for k in range(30):
        emu.receive(SYNC)
        rpdos(emu, cia402.CW_ENABLE_OPERATION, (k, -k))
        out.extend(emu.outbox)
        emu.outbox.clear()
    assert emu._steady.active and len(out) >= 60
    fields = [a for a in can.Message.__slots__ if a != "__weakref__"]
    for m in out:
        made = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=False,
                           data=bytes(m.data))
        assert type(m) is can.Message
        assert [getattr(m, a) for a in fields] == [getattr(made, a) for a in fields]
