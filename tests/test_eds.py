"""configs/sr800-drive.eds is the emulated drive's own dictionary: generated from it, loaded by
the `canopen` package, and every object in it read back over SDO from the emulator as its default."""

from __future__ import annotations

import can
import canopen
import pytest

import configs
from drivers.sr800sim.eds import SHIPPED, eds_text, main
from drivers.sr800sim.objects import OBJECTS

CONFIG = configs.load()


def test_the_shipped_eds_is_the_one_the_dictionary_generates(tmp_path) -> None:
    assert SHIPPED.read_text() == eds_text(CONFIG)
    assert main([str(tmp_path / "x.eds")]) == 0 and (tmp_path / "x.eds").read_text() == SHIPPED.read_text()


def test_canopen_imports_every_object_of_the_dictionary() -> None:
    od = canopen.import_od(str(SHIPPED), 1)
    found = {(index, sub) for index, sub in OBJECTS
             if (od[index] if sub == 0 and isinstance(od[index], canopen.objectdictionary.ODVariable)
                 else od[index][sub]) is not None}
    assert found == set(OBJECTS)


def _variables(od: canopen.ObjectDictionary):
    for obj in od.values():
        if isinstance(obj, canopen.objectdictionary.ODVariable):
            yield obj
        else:
            yield from obj.values()


@pytest.fixture
def network():
    # Robot at zero: position actual reads 0, as the dictionary's default says.
    bus = can.Bus(interface="sr800sim", channel="eds", config={"plant": {"q0_rad": [0.0, 0.0]}})
    net = canopen.Network(bus)
    net.NOTIFIER_CYCLE = 0.05
    net.connect()
    yield net
    net.disconnect()


@pytest.mark.parametrize("joint", [0, 1])
def test_every_object_reads_back_over_sdo_as_its_eds_default(network, tmp_path, joint: int) -> None:
    node_id = CONFIG.protocol.nodes[joint]
    source = SHIPPED  # joint 2's drive differs in its rated torque: its EDS comes from the same generator
    if joint:
        source = tmp_path / "j2.eds"
        source.write_text(eds_text(CONFIG, joint))
    od = canopen.import_od(str(source), node_id)
    node = network.add_node(canopen.RemoteNode(node_id, od))
    read = {}
    for var in _variables(od):
        read[(var.index, var.subindex)] = var.decode_raw(node.sdo.upload(var.index, var.subindex))
    assert set(read) == set(OBJECTS)
    assert read == {(v.index, v.subindex): v.default for v in _variables(od)}
