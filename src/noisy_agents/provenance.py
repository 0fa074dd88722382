"""What a run was made with (code version, libraries, machine) and how it was resumed.

A run directory's ``provenance.json`` says which commit of this package trained it (with a
``git_dirty`` flag for uncommitted changes to tracked files), the versions of the libraries
that shape its numbers, the CPU, the device and precision, the warm-up's length, and one entry
per resume (exact replay of the episodes, or fresh ones and why). Reports read it to say when
the runs of one table came from different code or were resumed inexactly.
"""

from __future__ import annotations

import platform
import subprocess
import sys
from datetime import datetime, timezone
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

from noisy_agents import __version__

if TYPE_CHECKING:
    import torch

    from noisy_agents.config import TrainConfig

#: Libraries recorded in every run: they change what a run computes.
CORE_PACKAGES = ("torch", "numpy", "gymnasium", "ale-py", "scikit-learn", "pybullet")
#: Recorded where the run has them loaded (a Doom env, an SB3 model).
OPTIONAL_PACKAGES = {"vizdoom": "vizdoom", "stable_baselines3": "stable-baselines3"}


def now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


@cache
def git_version() -> tuple[str | None, bool]:
    """This package's git commit and whether tracked files differ from it; ``(None, False)``
    outside a git checkout (an installed wheel)."""
    source = Path(__file__).resolve().parent

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", "-C", str(source), *args], capture_output=True, text=True, timeout=10
            )
        except (OSError, subprocess.TimeoutExpired):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return None, False
    status = git("status", "--porcelain", "--untracked-files=no", "--", ".")
    return commit, bool(status)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``'s), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def package_versions() -> dict[str, str]:
    """Versions of :data:`CORE_PACKAGES`, and of :data:`OPTIONAL_PACKAGES` that are loaded."""
    names = [*CORE_PACKAGES]
    names += [dist for module, dist in OPTIONAL_PACKAGES.items() if module in sys.modules]
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def ray_node_id() -> str | None:
    """The Ray node this process runs on, inside a Ray task (a sweep's run); else ``None``."""
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return None
    return ray.get_runtime_context().get_node_id()


def run_provenance(config: TrainConfig, device: torch.device, warmup_steps: int) -> dict[str, Any]:
    """The ``provenance.json`` of a run starting now with ``config`` on ``device``."""
    commit, dirty = git_version()
    return {
        "package_version": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "python": platform.python_version(),
        "packages": package_versions(),
        "cpu": cpu_model(),
        "hostname": platform.node(),
        "ray_node_id": ray_node_id(),
        "device": str(device),
        "precision": config.precision,
        "torch_threads": config.torch_threads,
        "started": now(),
        "warmup_steps": warmup_steps,
        "resumes": [],
    }


def resume_record(update: int, global_step: int, inexact_reason: str | None) -> dict[str, Any]:
    """One entry of ``provenance.json``'s ``resumes``: where the run resumed, whether its
    episodes were replayed exactly (else why not), and the code and machine that resumed it."""
    commit, dirty = git_version()
    return {
        "update": update,
        "global_step": global_step,
        "exact": inexact_reason is None,
        "reason": inexact_reason,
        "git_commit": commit,
        "git_dirty": dirty,
        "cpu": cpu_model(),
        "hostname": platform.node(),
        "ray_node_id": ray_node_id(),
        "time": now(),
    }
