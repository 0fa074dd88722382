"""The trainer's malloc settings: a minibatch's tensors reuse freed memory."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from noisy_agents.allocator import USER_SETTINGS, keep_freed_memory

# Five PPO-sized forward+backward passes of the policy after two first ones, in a fresh process
# (the settings are process-wide); prints the page faults of the five.
MINIBATCHES = """
import resource, sys, torch
from noisy_agents.agent.networks import ActorCritic
from noisy_agents.allocator import keep_freed_memory
if sys.argv[1] == "tuned":
    assert keep_freed_memory()
torch.set_num_threads(1)
policy = ActorCritic(18, ("int",))
frames = torch.randint(0, 256, (256, 4, 84, 84), dtype=torch.uint8)
def minibatch():
    policy.zero_grad(set_to_none=True)
    _, log_prob, entropy, values = policy.act(frames, torch.zeros(256, dtype=torch.long))
    (log_prob.mean() + entropy.mean() + values["int"].square().mean()).backward()
minibatch()
minibatch()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(5):
    minibatch()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def page_faults(mode: str) -> int:
    env = {k: v for k, v in os.environ.items() if k not in USER_SETTINGS}
    done = subprocess.run(
        [sys.executable, "-c", MINIBATCHES, mode], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return int(done.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_minibatches_reuse_freed_memory_instead_of_faulting_in_new_pages():
    default, tuned = page_faults("default"), page_faults("tuned")
    # A pass's activations and gradients are about 13,000 pages (50 MB). By default glibc gives
    # them back after some passes and not others (per pass, Intel Xeon: 0 or 3,200 or
    # 13,000-22,000 faults; 21,000-83,000 over the five); tuned, the second pass on faults in
    # nothing, but for an odd 3,200 (0-3,300 over the five).
    assert default > 15_000
    assert tuned < default / 4


def test_a_users_own_malloc_settings_win(monkeypatch):
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "0")
    assert not keep_freed_memory()
