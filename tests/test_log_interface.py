"""hil.log.interface: every logger a run can be given (the writer process's, the inline
writer's, the benchmarks' null one) has each member of the Logger protocol, its methods
with the protocol's parameters."""

from __future__ import annotations

import inspect

import pytest

from bench.bench_cycle import NullLogger
from configs import load as load_config
from hil.log.interface import Logger
from hil.log.logger import CycleLogger, InlineCycleLogger

METHODS = sorted(n for n, v in vars(Logger).items() if inspect.isfunction(v) and not n.startswith("_"))
PROPERTIES = (n for n, v in vars(Logger).items() if isinstance(v, property))
ATTRIBUTES = sorted({*Logger.__annotations__, *PROPERTIES})


def parameters(method) -> list[tuple[str, object]]:
    return [(p.name, p.default) for p in inspect.signature(method).parameters.values() if p.name != "self"]


@pytest.fixture(params=["process", "inline", "null"])
def logger(request, tmp_path):
    if request.param == "null":
        yield NullLogger()
        return
    config = load_config(sets=[f"log.writer={request.param}", "log.raw_frames=true"])
    log = CycleLogger.start(tmp_path / "x.mcap", config, {}, "", n_weights=0)
    assert isinstance(log, InlineCycleLogger) == (request.param == "inline")
    yield log
    log.close()


def test_the_protocol_names_what_a_run_uses():
    assert METHODS == ["close", "event", "frame", "record", "weights"]
    assert ATTRIBUTES == ["dropped_frames", "dropped_records", "frame_sink", "lost"]


def test_every_logger_implements_the_protocol(logger):
    for name in ATTRIBUTES:
        assert hasattr(logger, name), name
    for name in METHODS:
        assert parameters(getattr(type(logger), name)) == parameters(getattr(Logger, name)), name
