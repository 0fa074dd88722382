"""noisy-agents: self-supervised exploration by predicting auditory events."""

import os
import sys

# Between torch ops, OpenMP threads that spin-wait hold the core the env worker processes step
# on (libgomp's default spins 300,000 rounds), and threads that sleep at once (PASSIVE alone)
# wake late for the next op, which made the baselines' many small products 20-30% slower. So
# they spin 10,000 rounds, then sleep (BENCHMARKS.md). This only acts if torch is not imported
# yet; a user's own settings win.
#: What importing noisy_agents sets, unless the environment has it.
OPENMP_SETTINGS = {"OMP_WAIT_POLICY": "PASSIVE", "GOMP_SPINCOUNT": "10000"}
#: The environment's values of those before this import (None: unset); benchmarks run other
#: libraries with them.
USER_OPENMP = {name: os.environ.get(name) for name in OPENMP_SETTINGS}
#: Whether this process's OpenMP threads wait as chosen, by us or by the user (torch reads the
#: settings when it is imported).
OPENMP_CHOSEN = "torch" not in sys.modules or any(v is not None for v in USER_OPENMP.values())
for _name, _value in OPENMP_SETTINGS.items():
    os.environ.setdefault(_name, _value)

__version__ = "0.1.0"
