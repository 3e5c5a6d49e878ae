"""drivers/sr800sim/faults.py: fault injection through the emulator, seeded, reproducible,
counted."""

from __future__ import annotations

import pytest
from design_map import design_mapped
from emulator_frames import SYNC, drain, ready, rpdos

from configs import Config, ConfigError
from drivers import cia402, protocol
from drivers.sr800sim.emulator import Emulator

US = 1e-6


def cfg_with(**faults) -> Config:
    return design_mapped({"faults": faults})


def run(cfg: Config, cycles: int = 1000, torque: tuple[int, int] = (50, 50)) -> tuple[Emulator, list]:
    """Enable both drives, then `cycles` SYNC cycles; returns the emulator and its frames per cycle.

    The emulator's stats are reset after the enable sequence, so they count the cycles returned.
    """
    emu = Emulator(cfg)
    ready(emu, torque)
    drain(emu)
    emu.held.clear()
    for key in emu.stats:
        emu.stats[key] = 0
    per_cycle = []
    for _ in range(cycles):
        rpdos(emu, cia402.CW_ENABLE_OPERATION, torque)
        emu.receive(SYNC)
        while emu.release(None):  # the master listens through its receive window
            pass
        per_cycle.append([(m.timestamp, m.arbitration_id, bytes(m.data), m.is_error_frame)
                          for m in emu.outbox])
        emu.outbox.clear()
    return emu, per_cycle


def tpdos(cycle: list, cob: int) -> list:
    return [f for f in cycle if f[1] == cob]


def test_no_faults_by_default():
    emu, cycles = run(design_mapped(), 200)
    assert all(len(tpdos(c, 0x181)) == 1 and len(tpdos(c, 0x182)) == 1 for c in cycles)
    for key in ("dropped", "malformed_dlc", "malformed_id", "malformed_garbage", "encoder_glitches",
                "error_frames", "silenced_tx", "drive_faults"):
        assert emu.stats[key] == 0, key


def test_drop_rate_is_seeded_counted_and_per_node():
    emu, cycles = run(cfg_with(drop_rate=0.2, node=2))
    lost = [k for k, c in enumerate(cycles) if not tpdos(c, 0x182)]
    assert all(tpdos(c, 0x181) for c in cycles)  # node 1 untouched
    assert emu.stats["dropped"] == len(lost) and 150 < len(lost) < 250
    assert lost == [k for k, c in enumerate(run(cfg_with(drop_rate=0.2, node=2))[1]) if not tpdos(c, 0x182)]
    other_seed = run(cfg_with(drop_rate=0.2, node=2, seed=7))[1]
    assert lost != [k for k, c in enumerate(other_seed) if not tpdos(c, 0x182)]
    # another fault switched on does not change which frames are dropped
    both = run(cfg_with(drop_rate=0.2, node=2, encoder_glitch_rate=0.1))[1]
    assert lost == [k for k, c in enumerate(both) if not tpdos(c, 0x182)]


def test_delay_and_jitter_shift_replies():
    emu, cycles = run(cfg_with(delay_us=100.0), 50)
    t0 = emu.time_s - 0.049
    (first,), (second,) = tpdos(cycles[0], 0x181), tpdos(cycles[0], 0x182)
    assert first[0] == pytest.approx(t0 + (65 + 100 + 135) * US)
    assert second[0] == pytest.approx(t0 + (65 + 100 + 270) * US)
    # node 1 late by 300..350 us: node 2's frame wins the bus first, node 1 follows when ready
    emu, cycles = run(cfg_with(delay_us=300.0, jitter_us=50.0, node=1), 300)
    assert all([f[1] for f in c if f[1] in (0x181, 0x182)] == [0x182, 0x181] for c in cycles)
    t_sync = [emu.time_s - (299 - k) * 1e-3 for k in range(300)]
    pairs = list(zip(cycles, t_sync, strict=True))
    # (cycles with a heartbeat carry more frames: leave those out)
    extra = [tpdos(c, 0x181)[0][0] - t - (65 + 300 + 135) * US for c, t in pairs if len(c) == 2]
    assert min(extra) >= -1e-9 and max(extra) <= 50 * US + 1e-9 and max(extra) - min(extra) > 40 * US
    assert all(tpdos(c, 0x182)[0][0] == pytest.approx(t + 200 * US) for c, t in pairs)
    assert emu.stats["delayed"] >= 300
    assert cycles == run(cfg_with(delay_us=300.0, jitter_us=50.0, node=1), 300)[1]


def test_silence_is_a_cable_pull():
    emu, cycles = run(cfg_with(silence_at_s=0.5, node=1), 1000)
    t_first = emu.time_s - 0.999
    silent_from = round((0.5 - t_first) / 1e-3)
    assert all(tpdos(c, 0x181) for c in cycles[:silent_from])
    assert not any(f[1] in (0x181, 0x081, 0x701) for c in cycles[silent_from:] for f in c)
    assert all(tpdos(c, 0x182) for c in cycles)
    assert emu.stats["silenced_tx"] > 0 and emu.stats["silenced_rx"] > 0
    # the pulled drive stopped hearing RPDOs: its own watchdog took the torque off
    assert emu.drives[0].torque_nm == 0.0 and emu.drives[1].torque_nm != 0.0


def test_drive_fault_at_time_sends_emcy_once():
    emu, cycles = run(cfg_with(drive_fault_at_s=0.2), 400)
    emcy = [(k, f[1], protocol.decode_emcy(f[2])[:2])
            for k, c in enumerate(cycles) for f in c if f[1] in (0x81, 0x82)]
    assert [e[1:] for e in emcy] == [(0x81, (protocol.EMCY_MOTOR, 0x21)), (0x82, (protocol.EMCY_MOTOR, 0x21))]
    k = emcy[0][0]
    assert emu.time_s - (399 - k) * 1e-3 == pytest.approx(0.2)
    for cob in (0x181, 0x182):
        sw, _, torque = protocol.decode_tpdo1(tpdos(cycles[k], cob)[0][2])
        assert cia402.state_of(sw) is cia402.FAULT and torque == 0
    assert emu.stats["drive_faults"] == 2 and emu.stats["emcy"] == 2


def test_malformed_frames_of_each_kind():
    emu, cycles = run(cfg_with(malformed_rate=0.1), 1000)
    frames = [f for c in cycles for f in c]
    wrong_dlc = [f for f in frames if f[1] in (0x181, 0x182) and len(f[2]) != 8]
    unknown = [f for f in frames if f[1] in (0x481, 0x482)]
    s = emu.stats
    assert len(wrong_dlc) == s["malformed_dlc"] and len(unknown) == s["malformed_id"]
    assert min(s["malformed_dlc"], s["malformed_id"], s["malformed_garbage"]) > 30
    assert 150 < s["malformed_dlc"] + s["malformed_id"] + s["malformed_garbage"] < 250
    assert cycles == run(cfg_with(malformed_rate=0.1), 1000)[1]


def test_encoder_glitches_are_wild_and_counted():
    emu, cycles = run(cfg_with(encoder_glitch_rate=0.05, node=1), 1000)
    positions = [protocol.decode_tpdo1(tpdos(c, 0x181)[0][2])[1] for c in cycles]
    wild = [k for k, position in enumerate(positions) if abs(position - positions[0]) > 20_000]
    assert len(wild) == emu.stats["encoder_glitches"] and 25 < len(wild) < 80
    assert all(protocol.decode_tpdo1(tpdos(c, 0x182)[0][2])[1] < 70_000 for c in cycles)


def test_error_frames_per_cycle():
    emu, cycles = run(cfg_with(error_frame_rate=0.1), 1000)
    errors = [f for c in cycles for f in c if f[3]]
    assert len(errors) == emu.stats["error_frames"] and 60 < len(errors) < 140
    with_error = next(c for c in cycles if any(f[3] for f in c))
    assert [f[3] for f in with_error[:3]] == [True, False, False]  # error frame first, replies after it
    assert with_error[1][0] - with_error[0][0] == pytest.approx(135 * US)
    assert all(not f[1] & 0x40 for f in errors)  # not a bus-off report


def test_fault_settings_are_validated():
    for key, value in (("drop_rate", 1.5), ("malformed_rate", -0.1), ("jitter_us", -1.0)):
        with pytest.raises(ConfigError, match=f"faults.{key}"):
            cfg_with(**{key: value})
