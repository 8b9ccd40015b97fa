"""Shared fixtures. Every test that starts processes gets its own LCM bus in a
private network namespace (fgrl.transport.netns), so nothing reaches a real interface
and parallel runs cannot hear each other."""

from __future__ import annotations

import pytest

from fgrl.evaluation.runner import Evaluator
from fgrl.sim.process import start_sim
from fgrl.transport.netns import private_network


@pytest.fixture
def ros2_robot():
    """Ros2Robot(namespace, domain, stamped, ...) for one test, its participant deleted at the end."""
    from robot_emulators import Ros2Robot

    made = []

    def make(*args, **kw):
        made.append(Ros2Robot(*args, **kw))
        return made[-1]

    yield make
    for robot in made:
        robot.close()


@pytest.fixture
def lcm_bus():
    """The LCM URL of a bus in a fresh private network namespace."""
    with private_network() as url:
        yield url


@pytest.fixture
def sim_factory(lcm_bus, tmp_path):
    """Starts fgrl-sim processes on the private bus; stops them (by pid) afterwards."""
    started = []

    def start(*extra_args: str, prefix: str = "fgrl"):
        log = open(tmp_path / f"fgrl-sim-{len(started)}.log", "w+")
        child = start_sim(lcm_url=lcm_bus, prefix=prefix, extra_args=["--heartbeat", "0.2", *extra_args], stderr=log)
        child.log = log
        started.append(child)
        return child

    yield start
    for child in started:
        child.stop()
        child.log.close()


@pytest.fixture
def sim(sim_factory):
    """One lockstep fgrl-sim with the default profile and LiDAR."""
    return sim_factory()


@pytest.fixture
def evaluator(sim, lcm_bus):
    """fgrl-eval's batched runner (three worlds) on the private bus's fgrl-sim."""
    e = Evaluator(worlds=3, lcm_url=lcm_bus, prefix="fgrl")
    yield e
    e.close()


def pytest_collection_modifyitems(config, items):
    """Every test that starts processes (it asks for a private bus) is marked slow:
    `pytest -m "not slow"` is the quick loop of pure tests; `make test` runs everything."""
    for item in items:
        if "lcm_bus" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)
