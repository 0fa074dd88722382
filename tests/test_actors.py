"""The loops' shared pieces: the actors every loop acts through draw exactly what their random
source draws, and the reward networks' training loop steps once per minibatch of every epoch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from noisy_agents.agent.networks import ActorCritic, PolicyActor
from noisy_agents.intrinsic.actors import UniformActor
from noisy_agents.nn import train_minibatches

pytestmark = pytest.mark.usefixtures("one_thread")

IMAGES = torch.randint(0, 256, (3, 4, 84, 84), dtype=torch.uint8, generator=torch.manual_seed(0))


def test_uniform_actor_draws_one_integers_call_per_step():
    actor, rng = UniformActor(6, np.random.default_rng(5)), np.random.default_rng(5)
    for _ in range(4):
        acted = actor.act(IMAGES)
        np.testing.assert_array_equal(acted.actions.numpy(), rng.integers(0, 6, len(IMAGES)))
        assert acted.log_probs is None and acted.values == {}
    assert actor.rng.bit_generator.state == rng.bit_generator.state


def test_policy_actor_draws_what_the_policy_samples_from_its_generator():
    policy = ActorCritic(6, ("ext", "int"))
    actor = PolicyActor(policy, torch.Generator().manual_seed(3))
    generator = torch.Generator().manual_seed(3)
    for _ in range(3):
        acted = actor.act(IMAGES)
        actions, log_probs, _, values = policy.act(IMAGES, generator=generator)
        assert torch.equal(acted.actions, actions) and torch.equal(acted.log_probs, log_probs)
        assert acted.values.keys() == values.keys()
        assert all(torch.equal(acted.values[head], values[head]) for head in values)


def test_train_minibatches_steps_on_every_minibatch_of_every_epoch():
    """The same parameters as the loop written out, the minibatches drawn at each epoch's
    start, and each step's losses returned in order."""
    inputs, targets = torch.randn(12, 3), torch.randn(12)

    def model_and_optimizer() -> tuple[torch.nn.Linear, torch.optim.Optimizer]:
        model = torch.nn.Linear(3, 1)
        return model, torch.optim.Adam(model.parameters(), lr=0.1)

    def errors(model: torch.nn.Linear, rows: torch.Tensor) -> torch.Tensor:
        return (model(inputs[rows]).squeeze(1) - targets[rows]).square()

    torch.manual_seed(1)
    model, optimizer = model_and_optimizer()
    drawn, generator = [], torch.Generator().manual_seed(2)

    def minibatches() -> list[torch.Tensor]:
        drawn.append(len(drawn))
        return list(torch.randperm(12, generator=generator).split(4))

    def losses(rows: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"mean": errors(model, rows).mean(), "max": errors(model, rows).max()}

    history = train_minibatches(optimizer, 2, minibatches, losses)

    torch.manual_seed(1)
    reference, reference_optimizer = model_and_optimizer()
    generator, expected = torch.Generator().manual_seed(2), []
    for _ in range(2):
        for rows in torch.randperm(12, generator=generator).split(4):
            mean, largest = errors(reference, rows).mean(), errors(reference, rows).max()
            expected.append(mean.detach())
            reference_optimizer.zero_grad()
            (mean + largest).backward()
            reference_optimizer.step()
    assert drawn == [0, 1] and history["mean"].shape == history["max"].shape == (6,)
    assert torch.equal(history["mean"], torch.stack(expected))
    trained = zip(model.parameters(), reference.parameters(), strict=True)
    assert all(torch.equal(a, b) for a, b in trained)
