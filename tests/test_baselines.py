"""The baseline intrinsic rewards (ICM, RF, RND, Disagreement and their *-sound variants) on real
frames and sounds recorded from ALE games."""

from __future__ import annotations

import io

import pytest
import torch

from noisy_agents.errors import UserError
from noisy_agents.nn import EnsembleLinear
from noisy_agents.rewards import (
    REWARDS,
    EnvSpec,
    IntrinsicReward,
    Transitions,
    make_reward,
    random_transitions,
)
from noisy_agents.rewards.sound import BatchSoundFeatures

BASELINES = [
    "icm",
    "rf",
    "rnd",
    "disagreement",
    "icm-sound",
    "rf-sound",
    "rnd-sound",
    "disagreement-sound",
]
#: Small networks and a quick learning rate keep the whole file fast on two cores.
SMALL = {"hidden_dim": 64, "learning_rate": 1e-3, "epochs": 2, "minibatches": 2, "init_steps": 64}
#: The loss whose fall shows learning. ICM's forward targets are the very features its inverse
#: loss is reshaping, so its forward loss on a fixed batch may rise for a while; the inverse
#: loss may not.
LEARNING_LOSS = {"icm": "inverse_loss", "icm-sound": "inverse_loss"}
CPU = torch.device("cpu")


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def game() -> tuple[Transitions, EnvSpec]:
    """64 transitions of Frostbite; many of its steps make a sound."""
    return random_transitions("Frostbite", 32)


@pytest.fixture(scope="module")
def novel() -> Transitions:
    """Transitions none of the modules trained on: another game, other frames and sounds."""
    batch, _ = random_transitions("MsPacman", 32, seed=1)
    return batch


def small(name: str, seed: int, spec: EnvSpec) -> IntrinsicReward:
    return make_reward(name, spec, CPU, seed, **SMALL, feature_dim=32)


def warmed_up(name: str, spec: EnvSpec, batch: Transitions, seed: int = 0) -> IntrinsicReward:
    """A module past its random-action warm-up (one 64-step batch, which only fits statistics)."""
    module = small(name, seed, spec)
    assert module.warming_up
    assert torch.equal(module.compute(batch), torch.zeros(len(batch)))
    assert module.update(batch) == {}
    assert not module.warming_up
    return module


def updates(module: IntrinsicReward, batch: Transitions, n: int = 6) -> list[dict[str, float]]:
    return [module.update(batch) for _ in range(n)]


def test_all_registered() -> None:
    assert set(BASELINES) <= set(REWARDS)
    for name in BASELINES:
        assert REWARDS[name].uses_sound == name.endswith("-sound")


@pytest.mark.parametrize("name", BASELINES)
def test_reward_shape(name: str, game: tuple[Transitions, EnvSpec]) -> None:
    batch, spec = game
    rewards = warmed_up(name, spec, batch).compute(batch)
    assert rewards.shape == (len(batch),)
    assert rewards.dtype == torch.float32 and rewards.device == CPU
    assert torch.isfinite(rewards).all() and (rewards >= 0).all() and rewards.sum() > 0


@pytest.mark.parametrize("name", ["rnd", "icm"])
def test_a_device_string_builds_a_module_that_trains(
    name: str, game: tuple[Transitions, EnvSpec]
) -> None:
    """``make_reward(name, spec, "cpu")``, as the README writes it, past the warm-up."""
    batch, spec = game
    module = make_reward(name, spec, "cpu", 0, **SMALL, feature_dim=32)
    assert module.device == CPU
    module.update(batch)  # the warm-up: statistics only
    assert module.compute(batch).shape == (len(batch),)
    assert module.update(batch)


@pytest.mark.parametrize("name", BASELINES)
def test_loss_falls_and_trained_transitions_reward_less(
    name: str, game: tuple[Transitions, EnvSpec], novel: Transitions
) -> None:
    batch, spec = game
    module = warmed_up(name, spec, batch)
    key = LEARNING_LOSS.get(name)
    losses = [metrics[key] if key else sum(metrics.values()) for metrics in updates(module, batch)]
    assert losses[-1] < losses[0], losses
    assert module.compute(batch).mean() < module.compute(novel).mean()


@pytest.mark.parametrize("name", BASELINES)
def test_state_survives_a_checkpoint(name: str, game: tuple[Transitions, EnvSpec]) -> None:
    batch, spec = game
    module = warmed_up(name, spec, batch)
    module.update(batch)
    buffer = io.BytesIO()
    torch.save(module.state_dict(), buffer)
    buffer.seek(0)
    restored = small(name, 1, spec)
    restored.load_state_dict(torch.load(buffer, weights_only=True))
    assert not restored.warming_up
    assert torch.equal(restored.compute(batch), module.compute(batch))
    # Optimiser and minibatch order come back too: training goes on identically.
    assert restored.update(batch) == module.update(batch)
    assert torch.equal(restored.compute(batch), module.compute(batch))


@pytest.mark.parametrize("name", BASELINES)
def test_deterministic_given_seed(name: str, game: tuple[Transitions, EnvSpec]) -> None:
    batch, spec = game
    torch.manual_seed(123)
    expected = torch.rand(1)
    torch.manual_seed(123)
    first, second, other = (warmed_up(name, spec, batch, seed) for seed in (0, 0, 1))
    assert torch.equal(torch.rand(1), expected), "building a module must not draw global RNG"
    assert first.update(batch) == second.update(batch)
    assert torch.equal(first.compute(batch), second.compute(batch))
    other.update(batch)
    assert not torch.equal(first.compute(batch), other.compute(batch))


@pytest.mark.parametrize("name", ["icm", "rnd", "icm-sound", "rnd-sound"])
def test_only_listening_modules_hear(name: str, game: tuple[Transitions, EnvSpec]) -> None:
    batch, spec = game
    module = warmed_up(name, spec, batch)
    module.update(batch)
    silent = Transitions(
        batch.observations,
        batch.actions,
        batch.next_observations,
        torch.zeros_like(batch.sounds),
        batch.num_envs,
        torch.zeros_like(batch.observation_sounds),
    )
    changed = not torch.equal(module.compute(batch), module.compute(silent))
    assert changed == module.uses_sound


@pytest.mark.parametrize(
    ("name", "option"),
    [
        ("disagreement", {"ensemble_size": 1}),
        ("disagreement", {"bootstrap_keep": 0.0}),
        ("rnd", {"predictor_proportion": 1.5}),
        ("rf", {"init_steps": 0}),
        ("icm", {"minibatches": 0}),
    ],
)
def test_bad_options_are_user_errors(
    name: str, option: dict[str, float], game: tuple[Transitions, EnvSpec]
) -> None:
    with pytest.raises(UserError):
        make_reward(name, game[1], CPU, **option)


@pytest.mark.parametrize("name", ["rf", "disagreement-sound"])
def test_fixed_features_reuse_the_next_rows_encoding(name: str) -> None:
    """next_observations[i] is observations[i + num_envs] but at the rollout's last step and at
    episode ends: the cache encodes only those again, and gives what encoding all would."""
    batch, spec = random_transitions("Frostbite", 24, num_envs=3, max_episode_steps=10)
    module = small(name, 0, spec)
    module.update(batch)  # the warm-up fits the frame statistics
    features, next_features = module._fixed_features(batch)
    with torch.no_grad():
        expected = module._encode_frames(batch.next_observations)
        again = module._encode_frames(batch.observations)
    torch.testing.assert_close(features, again, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(next_features, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", ["icm", "rf"])
def test_frames_normalised_in_one_pass_as_written_out(name: str) -> None:
    """The encoder's input is bit for bit ``(frames.float() - mean) / std``, channels-last."""
    batch, spec = random_transitions("Frostbite", 24, num_envs=3, max_episode_steps=10)
    module = small(name, 0, spec)
    module.update(batch)  # the warm-up fits the frame statistics
    stats = module.statistics["observations"]
    expected = (batch.observations.float() - stats.mean.float()) / stats.var.sqrt().mean().float()
    normalised = module._normalised(batch.observations)
    assert torch.equal(normalised, expected)
    assert normalised.is_contiguous(memory_format=torch.channels_last)


def test_distinct_frames_hold_every_next_observation() -> None:
    batch, _ = random_transitions("Frostbite", 24, num_envs=3, max_episode_steps=10)
    frames, next_index = batch.distinct_frames()
    ends = int((~batch.next_is_following()).sum())
    assert 3 <= ends < len(batch) and len(frames) == len(batch) + ends
    assert torch.equal(frames[: len(batch)], batch.observations)
    assert torch.equal(frames[next_index], batch.next_observations)


class PlainAdam:
    """torch's default Adam, as the reference codes step (the modules use the fused kernel)."""

    def _setup(self, networks, fixed=()):
        super()._setup(networks, fixed)
        trainable = self.optimizer.param_groups[0]["params"]
        self.optimizer = torch.optim.Adam(trainable, lr=self.options.learning_rate)


class SeparateForwardModel(torch.nn.Module):
    """Large-scale curiosity's forward model as a model of its own, of ``nn.Linear`` layers: an
    ensemble's members, as they ran before the batched ensemble (and as their checkpoints are
    laid out)."""

    def __init__(self, in_dim: int, num_actions: int, out_dim: int, hidden_dim: int) -> None:
        super().__init__()
        self.num_actions = num_actions
        width = hidden_dim + num_actions
        self.inp = torch.nn.Linear(in_dim + num_actions, hidden_dim)
        self.blocks = torch.nn.ModuleList(
            torch.nn.ModuleList([torch.nn.Linear(width, hidden_dim) for _ in range(2)])
            for _ in range(4)
        )
        self.out = torch.nn.Linear(width, out_dim)

    def forward(self, x, actions):
        a = torch.nn.functional.one_hot(actions, self.num_actions).to(x.dtype)
        activation = torch.nn.LeakyReLU(0.2)
        h = activation(self.inp(torch.cat([x, a], 1)))
        for first, second in self.blocks:
            h = h + second(torch.cat([activation(first(torch.cat([h, a], 1))), a], 1))
        return self.out(torch.cat([h, a], 1))


class SeparateModels:
    """The forward models as separate models run one after another, starting from the batched
    module's weights."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        batched = self.networks["dynamics"]
        sizes = (
            batched.inp.in_features - batched.num_actions,
            batched.num_actions,
            batched.out.out_features,
            batched.inp.out_features,
        )
        models = torch.nn.ModuleList(
            SeparateForwardModel(*sizes) for _ in range(self.ensemble_size)
        )
        with torch.no_grad():
            for m, model in enumerate(models):
                for name, parameter in model.named_parameters():
                    member = batched.get_parameter(name)[m]
                    parameter.copy_(member.T if name.endswith("weight") else member)
        self._setup(
            {**self.networks, "dynamics": models},
            fixed=() if self.learns_features else ("encoder",),
        )

    def _predictions(self, inputs, actions):
        return torch.stack([model(inputs, actions) for model in self.networks["dynamics"]])


class StraightforwardRND(PlainAdam, REWARDS["rnd"]):
    """RND running its target on every minibatch, as written before the cache."""

    def _losses(self, batch, rows):
        frames, sound = self._inputs(batch, rows)
        target = self.networks["target"](frames, sound)
        errors = (self.networks["predictor"](frames, sound) - target).square().mean(1)
        return {"predictor_loss": errors.mean()}


class StraightforwardRF(PlainAdam, SeparateModels, REWARDS["rf"]):
    """RF encoding every next observation, as written before the reuse of the next row's."""

    def _fixed_features(self, batch):
        key = self._cache_key
        if key not in batch.derived:
            with torch.no_grad():
                batch.derived[key] = tuple(
                    self._encode_frames(f) for f in (batch.observations, batch.next_observations)
                )
        return batch.derived[key]


class StraightforwardICM(PlainAdam, SeparateModels, REWARDS["icm"]):
    """ICM encoding s_t and s_{t+1} of every row, as written before the reuse (on the same
    env-contiguous minibatches)."""

    def _trained_features(self, batch, rows):
        frames = torch.cat([batch.observations[rows], batch.next_observations[rows]])
        return self._features(frames).chunk(2)


class SeparateDisagreement(SeparateModels, REWARDS["disagreement"]):
    """Disagreement's models one after another, rewarding with torch's variance across the
    ensemble, and training each model on every row with the dropped rows' losses masked to
    zero, as the reference."""

    def _losses(self, batch, rows):
        inputs, _, next_features = self._encode(batch, rows)
        predictions = self._predictions(inputs, self._to_device(batch.actions, rows))
        losses = []
        for errors in self._errors(predictions, next_features):
            mask = (torch.rand(len(errors), generator=self.generator) < 0.8).to(errors)
            losses.append((mask * errors).sum() / mask.sum().clamp(min=1.0))
        return {"forward_loss": torch.stack(losses).sum()}

    def _rewards(self, batch, rows):
        inputs, _, _ = self._encode(batch, rows)
        predictions = self._predictions(inputs, self._to_device(batch.actions, rows))
        return predictions.var(0, unbiased=False).mean(-1)


class StraightforwardDisagreement(PlainAdam, SeparateDisagreement):
    """The reference's Disagreement, stepped by torch's default Adam."""


@pytest.mark.parametrize(
    ("name", "reference"),
    [
        ("rnd", StraightforwardRND),
        ("rf", StraightforwardRF),
        ("icm", StraightforwardICM),
        ("disagreement", StraightforwardDisagreement),
    ],
)
def test_optimised_modules_train_as_the_straightforward_ones(name, reference):
    """Same rewards, and after an update the same weights, up to float32 rounding, on a real
    batch with episode ends. The tolerances hold whatever kernels the CPU picks (AVX2, AVX-512):
    rewards to 1e-5 of their value, weights to 1e-6, a thousandth of one Adam step here."""
    batch, spec = random_transitions("Frostbite", 24, num_envs=3, max_episode_steps=10)
    modules = [small(name, 0, spec), reference(spec, CPU, 0, **SMALL, feature_dim=32)]
    before = [p.detach().clone() for p in modules[0].networks.parameters()]
    assert_same_weights(*modules)
    for module in modules:
        module.update(batch)  # warm-up
        module.update(batch)
    fresh = [Transitions(*(getattr(batch, f) for f in FIELDS)) for _ in modules]
    rewards = [module.compute(b) for module, b in zip(modules, fresh, strict=True)]
    torch.testing.assert_close(rewards[0], rewards[1], rtol=1e-5, atol=1e-7)
    assert_same_weights(*modules)
    after = modules[0].networks.parameters()
    moved = max((p - b).abs().max().item() for p, b in zip(after, before, strict=True))
    assert moved > 1e-4


def stacked_weights(module: IntrinsicReward) -> dict[str, torch.Tensor]:
    """A module's weights, separate forward models' stacked as the batched ones are."""
    weights, separate = {}, {}
    for name, parameter in module.networks.named_parameters():
        parts = name.split(".")
        if parts[0] == "dynamics" and parts[1].isdigit():
            name = ".".join([parts[0], *parts[2:]])
            member = parameter.T if name.endswith("weight") else parameter
            separate.setdefault(name, []).append(member)
        else:
            weights[name] = parameter
    return {**weights, **{name: torch.stack(members) for name, members in separate.items()}}


def assert_same_weights(module: IntrinsicReward, other: IntrinsicReward) -> None:
    """Up to float32 rounding: 1e-6, a thousandth of one Adam step here."""
    weights, others = stacked_weights(module), stacked_weights(other)
    assert weights.keys() == others.keys()
    for name, weight in weights.items():
        torch.testing.assert_close(weight, others[name], rtol=1e-5, atol=1e-6)


FIELDS = (
    "observations",
    "actions",
    "next_observations",
    "sounds",
    "num_envs",
    "observation_sounds",
)


def agree(reference: torch.Tensor, other: torch.Tensor) -> None:
    """Rewards of a bfloat16 module against the float32 one's: the same ranking and scale,
    within bfloat16's rounding (measured on 1,024-step Frostbite rollouts with the default
    sizes, ``benchmarks/precision_rewards.py``: 0.13-0.17% apart, correlation 0.99999), and
    not the float32 rewards themselves."""
    assert reference.dtype == other.dtype == torch.float32
    assert torch.corrcoef(torch.stack([reference, other]))[0, 1] > 0.99
    assert (other - reference).abs().mean() < 0.03 * reference.abs().mean()
    assert not torch.equal(reference, other)


@pytest.mark.parametrize("name", ["rf", "rnd", "icm", "disagreement-sound"])
def test_bfloat16_modules_reward_as_float32_ones_do(name: str) -> None:
    """``precision="bfloat16"``: the networks' products run in bfloat16 (AMX, tensor cores),
    the rewards and losses come out float32 and agree with a float32 module's after the same
    update on the same real batch."""
    batch, spec = random_transitions("Frostbite", 24, num_envs=3, max_episode_steps=10)
    # The methods' own step (SMALL's 1e-3 lets ICM's two encoders drift 4% apart in 4 steps).
    options = {**SMALL, "learning_rate": 1e-4, "feature_dim": 32}
    modules = {
        precision: make_reward(name, spec, CPU, 0, **options, precision=precision)
        for precision in ("float32", "bfloat16")
    }
    computed = []
    for layer in modules["bfloat16"].networks.modules():
        if isinstance(layer, torch.nn.Linear | torch.nn.Conv2d | EnsembleLinear):
            layer.register_forward_hook(lambda _, __, out: computed.append(out.dtype))
    for module in modules.values():
        module.update(batch)  # warm-up
        metrics = module.update(batch)
        assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())
    fresh = [Transitions(*(getattr(batch, f) for f in FIELDS)) for _ in modules]
    rewards = [m.compute(b) for m, b in zip(modules.values(), fresh, strict=True)]
    assert set(computed) == {torch.bfloat16}
    agree(*rewards)


def test_sound_features_stay_float32_inside_autocast() -> None:
    """The textures cluster and label AEP's events and feed the *-sound baselines: a bfloat16
    network's autocast must not reach the filterbank's products."""
    batch, spec = random_transitions("Frostbite", 24, num_envs=3)
    features = BatchSoundFeatures(spec)
    plain = features(Transitions(*(getattr(batch, f) for f in FIELDS)))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        under_autocast = features(Transitions(*(getattr(batch, f) for f in FIELDS)))
    assert torch.equal(plain, under_autocast)


def test_checkpoints_of_the_unfused_optimiser_load_fused() -> None:
    """A checkpoint from before the fused Adam goes on training with the fused kernel, as the
    module that wrote it would have."""
    batch, spec = random_transitions("Frostbite", 24, num_envs=3, max_episode_steps=10)
    old = StraightforwardRF(spec, CPU, 0, **SMALL, feature_dim=32)
    restored = reloaded(old, "rf", spec, batch)
    assert all(group["fused"] for group in restored.optimizer.param_groups)
    assert_train_alike(restored, old, batch)


def reloaded(old: IntrinsicReward, name: str, spec: EnvSpec, batch: Transitions) -> IntrinsicReward:
    """``old`` past its warm-up and one update on ``batch``, and a module ``name`` of another
    seed loading its checkpoint, saved and loaded as a file would be."""
    old.update(batch)  # warm-up
    old.update(batch)
    buffer = io.BytesIO()
    torch.save(old.state_dict(), buffer)
    buffer.seek(0)
    restored = small(name, 1, spec)
    restored.load_state_dict(torch.load(buffer, weights_only=True))
    return restored


def assert_train_alike(module: IntrinsicReward, other: IntrinsicReward, batch: Transitions) -> None:
    """The same losses from one more update of each on ``batch``."""
    metrics = [m.update(batch) for m in (module, other)]
    assert metrics[0].keys() == metrics[1].keys()
    for key, value in metrics[0].items():
        assert value == pytest.approx(metrics[1][key], rel=1e-5)


@pytest.mark.parametrize(
    ("name", "separate"),
    [
        ("icm", type("SeparateICM", (SeparateModels, REWARDS["icm"]), {})),
        ("disagreement", SeparateDisagreement),
    ],
)
def test_checkpoints_of_separate_forward_models_load_batched(name, separate) -> None:
    """A checkpoint from before the batched ensemble (each forward model its own ``nn.Linear``
    layers, ICM's encoder and inverse model around them) goes on training as the module that
    wrote it would have: same losses, same weights, same rewards."""
    batch, spec = random_transitions("Frostbite", 24, num_envs=3, max_episode_steps=10)
    old = separate(spec, CPU, 0, **SMALL, feature_dim=32)
    restored = reloaded(old, name, spec, batch)
    assert_same_weights(restored, old)
    assert_train_alike(restored, old, batch)
    assert_same_weights(restored, old)
    fresh = [Transitions(*(getattr(batch, f) for f in FIELDS)) for _ in range(2)]
    torch.testing.assert_close(
        restored.compute(fresh[0]), old.compute(fresh[1]), rtol=1e-5, atol=1e-7
    )
