"""noisy-agents: self-supervised exploration by predicting auditory events."""

import os
import sys

# OpenMP threads that spin-wait after each torch op hold the core the env worker processes step
# on. Waiting passively made sharded PPO rollouts 16-33% faster on 2 cores, and the PPO update no
# slower (BENCHMARKS.md). It only acts if torch is not imported yet; a user's own setting wins.
#: ``OMP_WAIT_POLICY`` as it was before this import (None: unset); benchmarks run other libraries
#: with it.
USER_OMP_WAIT_POLICY = os.environ.get("OMP_WAIT_POLICY")
#: Whether this process's OpenMP threads wait passively (torch reads the setting when imported).
PASSIVE_OPENMP = (USER_OMP_WAIT_POLICY or "").upper() == "PASSIVE" or (
    USER_OMP_WAIT_POLICY is None and "torch" not in sys.modules
)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
