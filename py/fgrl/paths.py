"""Where the built programs, the shipped models and the repository are."""

from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
SHIPPED_MODELS = REPO_ROOT / "models"  # the trained models the repository ships (models/README.md)


def in_repository(path: Path) -> str:
    """A path as the project's records name it: from the repository's top when it lies inside."""
    try:
        return Path(path).resolve().relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return str(path)


def shipped_model(name: str = "navigator.pt") -> Path:
    """One of the shipped models (models/README.md); by default the default policy of fgrl-drive and
    fgrl-field-trial, models/navigator.pt (FGRL trained along the navigator's way: models/navigator.md
    says why it is the default). Where torch is not installed (a robot's install, make robot) a .pt name
    gives its ONNX export beside it, which decides the same (to 1e-5: tests/test_onnx.py)."""
    path = SHIPPED_MODELS / name
    if path.suffix == ".pt" and importlib.util.find_spec("torch") is None:
        return path.with_suffix(".onnx")
    return path


def _binary(name: str, env: str) -> Path:
    if os.environ.get(env):
        return Path(os.environ[env])
    built = REPO_ROOT / "cpp" / "build" / name
    if built.is_file():
        return built
    found = shutil.which(name)
    if found:
        return Path(found)
    raise FileNotFoundError(f"{name} is not built: run `make sim` in {REPO_ROOT} (or set {env})")


def sim_binary() -> Path:
    """The simulator, cpp/build/fgrl-sim (override with FGRL_SIM)."""
    return _binary("fgrl-sim", "FGRL_SIM")


def sim_bench_binary() -> Path:
    """The core benchmark, cpp/build/fgrl-sim-bench (override with FGRL_SIM_BENCH)."""
    return _binary("fgrl-sim-bench", "FGRL_SIM_BENCH")


def c_client_binary() -> Path:
    """The C client of the simulator's interface, cpp/build/fgrl-c-client (override with FGRL_C_CLIENT)."""
    return _binary("fgrl-c-client", "FGRL_C_CLIENT")
