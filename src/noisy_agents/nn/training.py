"""How the reward modules train their networks: epochs of minibatch steps of one optimiser.

Every module that learns from a rollout (the baselines of ``rewards/baselines/prediction.py``, AEP's
phase-2 network in ``rewards/aep/targets.py``) runs the same loop through
:func:`train_minibatches`; each keeps its own optimiser, its own minibatches and its own losses.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch


def train_minibatches(
    optimizer: torch.optim.Optimizer,
    epochs: int,
    minibatches: Callable[[], Sequence[torch.Tensor]],
    losses: Callable[[torch.Tensor], dict[str, torch.Tensor]],
) -> dict[str, torch.Tensor]:
    """``epochs`` passes, each over the row-index tensors that ``minibatches()`` draws at the
    pass's start; per minibatch ``rows``, one ``optimizer`` step on the sum of ``losses(rows)``
    (scalar losses by name, computed before the gradients are cleared).

    Returns each loss's value at every step, in step order, ``(steps,)`` by name, detached and
    where the losses were computed: nothing here waits for the device, so the caller copies what
    it logs to the host once per update rather than once per step.
    """
    history: list[dict[str, torch.Tensor]] = []
    for _ in range(epochs):
        for rows in minibatches():
            step = losses(rows)
            optimizer.zero_grad(set_to_none=True)
            sum(step.values()).backward()
            optimizer.step()
            history.append({name: value.detach() for name, value in step.items()})
    return {name: torch.stack([step[name] for step in history]) for name in history[0]}
