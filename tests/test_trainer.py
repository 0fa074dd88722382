"""PPO pieces, the training loop end to end, resume, and the command line's bad-input errors."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from rollouts import TINY_AEP, StatelessReward, tiny_config, train

import noisy_agents
from noisy_agents.agent.networks import ActorCritic
from noisy_agents.agent.ppo import PPOBatch, PPOSettings, gae, ppo_update
from noisy_agents.agent.trainer import Trainer
from noisy_agents.cli import main
from noisy_agents.config import TrainConfig
from noisy_agents.envs import make
from noisy_agents.errors import UserError
from noisy_agents.intrinsic.normalization import IntrinsicRewardNormalizer
from noisy_agents.nn import FloatFrames
from noisy_agents.resolution import create_run, resolve_config
from noisy_agents.rewards import REWARDS, register
from noisy_agents.runs import RunDirectory


def test_gae_episodic_and_non_episodic():
    rewards = torch.tensor([[1.0], [0.0], [2.0]])
    values = torch.tensor([[0.5], [0.5], [0.5]])
    dones = torch.tensor([[False], [True], [False]])
    next_value = torch.tensor([1.0])
    gamma, lam = 0.9, 1.0
    adv, ret = gae(rewards, values, next_value, dones, gamma, lam, episodic=True)
    # Lambda 1: returns are discounted sums, cut after the episode ends at t=1.
    torch.testing.assert_close(ret[:, 0], torch.tensor([1.0, 0.0, 2.0 + 0.9 * 1.0]))
    _, ret_all = gae(rewards, values, next_value, dones, gamma, lam, episodic=False)
    expected_t0 = 1.0 + 0.9 * 0.0 + 0.81 * 2.0 + 0.729 * 1.0
    assert ret_all[0, 0].item() == pytest.approx(expected_t0)
    torch.testing.assert_close(adv, ret - values)


def test_intrinsic_returns_are_discounted_along_time_for_each_env():
    normalizer = IntrinsicRewardNormalizer(num_envs=2, gamma=0.5)
    rewards = torch.tensor([[1.0, 10.0], [1.0, 10.0], [1.0, 10.0]])
    normalised = normalizer(rewards)
    torch.testing.assert_close(
        normalizer.discounted_return, torch.tensor([1.75, 17.5], dtype=torch.float64)
    )
    returns = torch.tensor([1.0, 1.5, 1.75, 10.0, 15.0, 17.5], dtype=torch.float64)
    torch.testing.assert_close(normalised, (rewards / returns.std(unbiased=False)).float())


@pytest.mark.slow
def test_ppo_learns_a_contextual_bandit():
    """The image says which of 2 actions pays 1: PPO must move from chance to near 1."""
    torch.manual_seed(0)
    policy = ActorCritic(num_actions=2, value_heads=("ext",))
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3, eps=1e-5)
    settings = PPOSettings(
        clip_coef=0.2,
        ent_coef=0.0,
        vf_coef=0.5,
        max_grad_norm=0.5,
        update_epochs=4,
        num_minibatches=2,
    )
    generator = torch.Generator().manual_seed(0)
    mean_rewards = []
    for _ in range(12):
        context = torch.randint(0, 2, (32,))
        images = (
            (context * 255).to(torch.uint8)[:, None, None, None].expand(32, 4, 84, 84).contiguous()
        )
        with torch.no_grad():
            actions, log_probs, _, values = policy.act(images)
        rewards = (actions == context).float()
        mean_rewards.append(rewards.mean().item())
        returns = {"ext": rewards}
        ppo_update(
            policy,
            optimizer,
            settings,
            PPOBatch(
                FloatFrames(images),
                actions,
                log_probs,
                rewards - values["ext"],
                returns,
                {"ext": values["ext"]},
            ),
            generator,
        )
    assert np.mean(mean_rewards[:2]) < 0.75
    assert np.mean(mean_rewards[-3:]) > 0.9


# ------------------------------------------------------------------------ end to end
def straightforward_ppo_update(
    policy,
    optimizer,
    settings,
    images,
    actions,
    old_log_probs,
    advantages,
    returns,
    old_values,
    generator,
):
    """CleanRL's update written out plainly: contiguous float frames, fancy indexing."""
    minibatch_size = len(actions) // settings.num_minibatches
    losses = []
    for _ in range(settings.update_epochs):
        order = torch.randperm(len(actions), generator=generator)
        for start in range(0, len(actions), minibatch_size):
            mb = order[start : start + minibatch_size]
            hidden = policy.torso(images[mb].to(torch.get_default_dtype()) / 255.0)
            distribution = torch.distributions.Categorical(logits=policy.actor(hidden))
            log_ratio = distribution.log_prob(actions[mb]) - old_log_probs[mb]
            ratio = log_ratio.exp()
            adv = (advantages[mb] - advantages[mb].mean()) / (advantages[mb].std() + 1e-8)
            clipped_ratio = ratio.clamp(1 - settings.clip_coef, 1 + settings.clip_coef)
            policy_loss = torch.max(-adv * ratio, -adv * clipped_ratio).mean()
            value_loss = 0.0
            for head, critic in policy.critics.items():
                value = critic(hidden).squeeze(-1)
                old, target = old_values[head][mb], returns[head][mb]
                clipped = old + (value - old).clamp(-settings.clip_coef, settings.clip_coef)
                value_loss = (
                    value_loss
                    + 0.5 * torch.max((value - target) ** 2, (clipped - target) ** 2).mean()
                )
            entropy = distribution.entropy().mean()
            loss = policy_loss - settings.ent_coef * entropy + settings.vf_coef * value_loss
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), settings.max_grad_norm)
            optimizer.step()
            losses.append((policy_loss.item(), value_loss.item(), entropy.item()))
    return losses[-1]


@pytest.fixture
def float64_default():
    """Both updates in float64: float32 sums round differently on different CPUs (oneDNN picks
    other kernels with AVX-512 than with AVX2), float64's rounding is 1e-9 times smaller."""
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(previous)


def _update_both_ways(images, returns_offset: float = 0.0):
    """One optimised and one straightforward update of the same policy on the same batch; the
    straightforward one's returns are scaled by ``1 + returns_offset`` (0: the very same batch)."""
    torch.manual_seed(0)
    policy = ActorCritic(num_actions=18, value_heads=("ext", "int"))
    reference, initial = copy.deepcopy(policy), copy.deepcopy(policy)
    actions = torch.randint(0, 18, (64,))
    with torch.no_grad():
        _, old_log_probs, _, old_values = policy.act(images, actions)
    advantages = torch.randn(64)
    returns = {head: value + torch.randn(64) for head, value in old_values.items()}
    settings = PPOSettings(0.1, 0.01, 0.5, 0.5, update_epochs=3, num_minibatches=4)
    optimised = ppo_update(
        policy,
        torch.optim.Adam(policy.parameters(), lr=2.5e-4, eps=1e-5, fused=True),
        settings,
        PPOBatch(
            FloatFrames(images),
            actions,
            old_log_probs,
            advantages,
            returns,
            old_values,
        ),
        torch.Generator().manual_seed(1),
    )
    reference_returns = {head: r * (1.0 + returns_offset) for head, r in returns.items()}
    straightforward = straightforward_ppo_update(
        reference,
        torch.optim.Adam(reference.parameters(), lr=2.5e-4, eps=1e-5),
        settings,
        images,
        actions,
        old_log_probs,
        advantages,
        reference_returns,
        old_values,
        torch.Generator().manual_seed(1),
    )
    return optimised, straightforward, policy, reference, initial


def _largest_weight_difference(policy, reference) -> float:
    return max(
        (p - q).abs().max().item()
        for p, q in zip(policy.parameters(), reference.parameters(), strict=True)
    )


#: Largest weight difference the two float64 updates may show. Measured on an Intel AVX-512
#: host: 8.9e-16 (float32 there: 8.6e-5); returns off by 0.1% give 7.7e-4, off by 1e-6 give 1e-7.
SAME_UPDATE_TOLERANCE = 1e-10


@pytest.mark.slow
def test_optimised_update_gives_the_straightforward_losses_and_weights(float64_default):
    """ppo_update converts frames once to channels-last floats and gathers minibatches with
    index_select, and the trainer's Adam is fused (all faster on the CPU): on a fixed batch of
    real Frostbite frames they must match the plain update's losses and weights, and a batch
    whose returns are off by 0.1% must not."""
    envs = make("Frostbite", num_envs=4, seed=0)
    envs.reset()
    frames = np.stack([envs.step(envs.action_space.sample())[0]["image"] for _ in range(16)])
    envs.close()
    images = torch.from_numpy(frames.reshape(64, 4, 84, 84))

    optimised, (policy_loss, value_loss, entropy), policy, reference, initial = _update_both_ways(
        images
    )
    assert optimised["policy_loss"] == pytest.approx(policy_loss, rel=1e-9, abs=1e-12)
    assert optimised["value_loss"] == pytest.approx(value_loss, rel=1e-9)
    assert optimised["entropy"] == pytest.approx(entropy, rel=1e-9)
    assert _largest_weight_difference(policy, reference) < SAME_UPDATE_TOLERANCE
    assert _largest_weight_difference(policy, initial) > 1e-4  # 12 Adam steps of 2.5e-4 moved

    *_, off_policy, off_reference, _ = _update_both_ways(images, returns_offset=1e-3)
    assert _largest_weight_difference(off_policy, off_reference) > 100 * SAME_UPDATE_TOLERANCE


def _frostbite_images(count: int) -> torch.Tensor:
    """``count`` real Frostbite observations (a multiple of 4), random actions from a reset."""
    envs = make("Frostbite", num_envs=4, seed=0)
    envs.reset()
    frames = [envs.step(envs.action_space.sample())[0]["image"] for _ in range(count // 4)]
    envs.close()
    return torch.from_numpy(np.stack(frames).reshape(count, 4, 84, 84))


def test_a_bfloat16_policy_computes_its_torso_in_bfloat16_and_learns_as_float32_does():
    """Mixed precision: the torso's convolutions and linear layer run in bfloat16, the heads
    and losses in float32; on real frames its outputs stay within bfloat16's rounding of the
    float32 policy's, and one PPO update moves the weights the same way."""
    images = _frostbite_images(64)
    torch.manual_seed(0)
    single = ActorCritic(18, ("ext",))
    mixed = ActorCritic(18, ("ext",), precision="bfloat16")
    mixed.load_state_dict(single.state_dict())
    computed = []
    for layer in mixed.torso:
        layer.register_forward_hook(lambda _, __, out: computed.append(out.dtype))
    actions = torch.randint(0, 18, (64,))
    with torch.no_grad():
        _, single_log_probs, _, single_values = single.act(images, actions)
        _, mixed_log_probs, _, mixed_values = mixed.act(images, actions)
    assert set(computed) == {torch.bfloat16}
    assert mixed_log_probs.dtype == mixed_values["ext"].dtype == torch.float32
    assert (mixed_log_probs - single_log_probs).abs().max() < 1e-3
    assert (mixed_values["ext"] - single_values["ext"]).abs().max() < 1e-2
    assert (mixed_log_probs - single_log_probs).abs().max() > 0  # not float32 in disguise

    initial = [p.detach().clone() for p in single.parameters()]
    settings = PPOSettings(0.1, 0.01, 0.5, 0.5, update_epochs=2, num_minibatches=2)
    advantages = torch.randn(64)
    returns = {"ext": single_values["ext"] + torch.randn(64)}
    for policy, frames in ((single, FloatFrames(images)), (mixed, FloatFrames(images))):
        if policy is mixed:
            frames = frames.to(torch.bfloat16)
        ppo_update(
            policy,
            torch.optim.SGD(policy.parameters(), lr=0.01),  # steps along the gradients,
            settings,
            PPOBatch(
                frames,
                actions,
                single_log_probs,
                advantages,
                returns,
                single_values,
            ),
            torch.Generator().manual_seed(1),
        )
    for start, p, q in zip(initial, single.parameters(), mixed.parameters(), strict=True):
        assert p.dtype == q.dtype == torch.float32
        single_step, mixed_step = (p - start).flatten(), (q - start).flatten()
        assert torch.cosine_similarity(single_step, mixed_step, dim=0) > 0.9


def test_a_bfloat16_run_trains_saves_its_precision_and_plays(tmp_path, capsys):
    run = train(tiny_config(tmp_path, method="ppo", steps=128, precision="bfloat16"))
    assert TrainConfig.load(run.config_path).precision == "bfloat16"
    assert len(run.metrics_log().rows()) == 2
    assert main(["evaluate", str(run.path), "--episodes", "1", "--max-steps", "20"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 1


def test_a_bfloat16_run_computes_its_reward_networks_in_bfloat16_too(tmp_path):
    """--precision is that of every network of the run: the reward module's options say it,
    in config.json too, and its networks' products run in bfloat16."""
    options = {"init_steps": 64, "feature_dim": 32, "hidden_dim": 32}
    config = tiny_config(tmp_path, method="rf", precision="bfloat16", reward_options=options)
    run = create_run(config.run_dir, config)
    trainer = Trainer(config, run)
    assert trainer.rewards.module.options.precision == "bfloat16"
    computed = []
    trainer.rewards.module.networks["dynamics"].out.register_forward_hook(
        lambda _, __, out: computed.append(out.dtype)
    )
    trainer.train()
    assert TrainConfig.load(run.config_path).reward_options["precision"] == "bfloat16"
    assert computed and set(computed) == {torch.bfloat16}
    rewards = [float(row["intrinsic_reward_mean"]) for row in run.metrics_log().rows()]
    # The warm-up ran before step 0: both updates are rewarded.
    assert all(0 < reward < float("inf") for reward in rewards) and len(rewards) == 2


def test_a_reward_option_precision_unlike_the_runs_is_refused(tmp_path):
    config = tiny_config(tmp_path, method="rf", reward_options={"precision": "bfloat16"})
    with pytest.raises(UserError, match="set it with --precision"):
        config.validate()
    assert (
        resolve_config(tiny_config(tmp_path, method="icm")).reward_options["precision"] == "float32"
    )


def test_bfloat16_on_a_cpu_without_bfloat16_instructions_warns(tmp_path):
    """oneDNN limited to AVX2 (as on an AMD EPYC host of this machine kind) emulates bfloat16."""
    argv = ["train", "--method", "ppo", "--precision", "bfloat16", "--steps", "64"]
    argv += ["--num-envs", "2", "--rollout-steps", "32", "--update-epochs", "1"]
    argv += ["--num-minibatches", "2", "--torch-threads", "1", "--no-progress"]
    finished = subprocess.run(
        [sys.executable, "-m", "noisy_agents", *argv, "--run-dir", str(tmp_path / "run")],
        env={**os.environ, "ONEDNN_MAX_CPU_ISA": "AVX2"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert finished.returncode == 0, finished.stderr
    assert "this CPU has no bfloat16 instructions" in finished.stderr


def test_short_aep_run_writes_the_whole_run_directory(tmp_path):
    run = train(tiny_config(tmp_path, steps=192, checkpoint_every=2))
    assert TrainConfig.load(run.config_path).method == "aep"
    rows = run.metrics_log().rows()
    assert [int(r["update"]) for r in rows] == [1, 2, 3]
    assert [int(r["global_step"]) for r in rows] == [64, 128, 192]
    for column in ("sps", "intrinsic_reward_mean", "extrinsic_return_mean", "phase", "n_events"):
        assert column in rows[0]
    # The phase after each update: the first rollout ended phase 1 (64 steps collected).
    assert [float(r["phase"]) for r in rows] == [2.0, 2.0, 2.0]
    assert float(rows[-1]["n_events"]) >= 2
    assert float(rows[-1]["intrinsic_reward_mean"]) > 0
    episodes = (run.path / "episodes.csv").read_text().splitlines()[0].split(",")
    assert episodes[:4] == ["global_step", "env_index", "extrinsic_return", "length"]
    assert (run.checkpoints / "latest.pt").exists() and (
        run.checkpoints / "update_000002.pt"
    ).exists()
    assert list(run.tensorboard.glob("events.out.tfevents.*"))
    assert (run.events / "centres.npy").exists() and (run.events / "examples.npz").exists()
    state = torch.load(run.latest_checkpoint, weights_only=True)
    assert state["update"] == 3 and state["global_step"] == 192


def test_plain_ppo_with_extrinsic_episodes_is_logged(tmp_path):
    run = train(
        tiny_config(
            tmp_path, env="Pong", method="ppo", steps=64, env_options={"max_episode_steps": 20}
        )
    )
    episodes = run.episodes_log().rows()
    assert len(episodes) >= 2 and all(int(e["length"]) == 20 for e in episodes)
    assert float(run.metrics_log().rows()[-1]["extrinsic_return_mean"]) <= 0  # Pong scores -1s


def test_intrinsic_plus_extrinsic_trains_two_value_heads(tmp_path):
    run = train(
        tiny_config(
            tmp_path, env="Pong", extrinsic=True, steps=128, env_options={"max_episode_steps": 20}
        )
    )
    state = torch.load(run.latest_checkpoint, weights_only=True)
    heads = {key.split(".")[1] for key in state["policy"] if key.startswith("critics.")}
    assert heads == {"ext", "int"}
    assert np.isfinite(float(run.metrics_log().rows()[-1]["value_loss"]))


@pytest.mark.slow
def test_killed_run_resumes_with_an_unbroken_metrics_file(tmp_path):
    run_dir = tmp_path / "killed"
    command = [
        sys.executable,
        "-m",
        "noisy_agents",
        "train",
        "--env",
        "Pong",
        "--method",
        "ppo",
        "--steps",
        "1024",
        "--num-envs",
        "2",
        "--rollout-steps",
        "32",
        "--torch-threads",
        "1",
        "--run-dir",
        str(run_dir),
        "--no-progress",
    ]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = run_dir / "metrics.csv"
    deadline = time.time() + 120
    while time.time() < deadline:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 4:
            break
        time.sleep(0.2)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    killed_at = len(metrics.read_text().splitlines()) - 1
    assert 3 <= killed_at < 16
    assert main(["resume", str(run_dir), "--no-progress"]) == 0
    rows = RunDirectory(run_dir).metrics_log().rows()
    assert [int(r["update"]) for r in rows] == list(range(1, 17))
    assert [int(r["global_step"]) for r in rows] == [64 * u for u in range(1, 17)]
    assert main(["resume", str(run_dir), "--no-progress"]) == 0  # finished: nothing to do


def test_evaluate_prints_json(tmp_path, capsys):
    run = train(tiny_config(tmp_path, env="Pong", method="ppo", steps=64))
    assert main(["evaluate", str(run.path), "--episodes", "2", "--max-steps", "30"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2 and len(result["returns"]) == 2
    assert result["max_return"] >= result["mean_return"]


# ------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--env", "Frostbit"], "unknown environment 'Frostbit'; did you mean Frostbite"),
        (["train", "--method", "curiosity"], "unknown method 'curiosity'"),
        (["train", "--reward-option", "wings=2"], "has no option wings"),
        (
            ["train", "--method", "icm", "--reward-option", "collect_steps=10"],
            "method 'icm' has no option collect_steps",
        ),
    ],
)
def test_bad_train_arguments_exit_2_with_one_error_line(
    argv, message, capsys, tmp_path, error_line
):
    assert main([*argv, "--run-dir", str(tmp_path / "never")]) == 2
    assert message in error_line()
    assert not (tmp_path / "never").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--steps", "0"],
        ["train", "--num-envs", "-3"],
        ["train", "--device", "tpu"],
        ["train", "--precision", "float16"],
        ["bench", "--precision", "half"],
    ],
)
def test_bad_flag_values_exit_2(argv, capsys, error_line):
    with pytest.raises(SystemExit) as exited:
        main(argv)
    assert exited.value.code == 2
    error_line()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["bench", "--methods", "ppo", "curiosity"], "unknown method(s) curiosity"),
        (["bench", "--updates", "2"], "--updates must be more than the 2 untimed"),
        (["bench", "--torch-threads", "-1"], "--torch-threads must be an integer in [0, "),
    ],
)
def test_bad_bench_arguments_exit_2_before_measuring(argv, message, capsys, error_line):
    assert main(argv) == 2
    assert message in error_line()


def test_missing_and_corrupt_run_directories(tmp_path, capsys, error_line):
    assert main(["resume", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in error_line()
    run = train(tiny_config(tmp_path, env="Pong", method="ppo", steps=64))
    run.latest_checkpoint.write_bytes(b"not a checkpoint")
    assert main(["evaluate", str(run.path), "--episodes", "1", "--max-steps", "50"]) == 0
    assert "resuming from update_000001.pt" in capsys.readouterr().err  # the periodic one
    (run.checkpoints / "update_000001.pt").write_bytes(b"nor this")
    assert main(["evaluate", str(run.path)]) == 2
    assert "no readable checkpoint" in error_line()
    run.config_path.write_text("{ broken")
    assert main(["resume", str(run.path)]) == 2
    assert "not valid JSON" in error_line()


def test_checkpoint_from_another_config_is_refused(tmp_path, capsys, error_line):
    run = train(tiny_config(tmp_path, env="Pong", method="ppo", steps=64))
    config = json.loads(run.config_path.read_text())
    config["steps"] = 128
    config["learning_rate"] = 1e-3
    run.config_path.write_text(json.dumps(config))
    assert main(["resume", str(run.path)]) == 2
    assert "another config (differs in: learning_rate, steps)" in error_line()


@pytest.fixture
def nan_reward():
    @register("test-nan")
    class NanReward(StatelessReward):
        """A NaN in its second rollout's rewards."""

        calls = 0

        def compute(self, batch):
            NanReward.calls += 1
            rewards = torch.zeros(len(batch))
            rewards[3] = float("nan") if NanReward.calls == 2 else 0.0
            return rewards

    yield "test-nan"
    del REWARDS["test-nan"]


def test_nan_reward_stops_the_run_after_saving_a_checkpoint(
    tmp_path, capsys, nan_reward, error_line
):
    argv = [
        "train",
        "--env",
        "Pong",
        "--method",
        nan_reward,
        "--steps",
        "128",
        "--num-envs",
        "2",
        "--rollout-steps",
        "32",
        "--run-dir",
        str(tmp_path / "nan"),
        "--no-progress",
    ]
    assert main(argv) == 2
    line = error_line()
    assert "non-finite intrinsic reward from method 'test-nan' at update 2" in line
    assert "latest.pt keeps update 1" in line
    checkpoints = tmp_path / "nan" / "checkpoints"
    assert torch.load(checkpoints / "latest.pt", weights_only=True)["update"] == 1
    assert (checkpoints / "failure.pt").exists()


SMALL_OPTIONS = {
    "aep": TINY_AEP,
    "aep-random-collection": TINY_AEP,
    "sound-novelty": {},
    "sound-regression": TINY_AEP,
    **{
        name: {"init_steps": 64}
        for name in ("icm", "rf", "rnd", "disagreement")
        for name in (name, f"{name}-sound")
    },
    "audio-visual": {"init_steps": 64},
}


@pytest.mark.slow
@pytest.mark.parametrize("method", sorted(m for m in REWARDS if m != "test-nan"))
def test_every_method_trains_end_to_end_on_a_real_game(method, tmp_path):
    run = train(
        tiny_config(
            tmp_path, method=method, steps=192, reward_options=SMALL_OPTIONS.get(method, {})
        )
    )
    rows = run.metrics_log().rows()
    assert [int(r["global_step"]) for r in rows] == [64, 128, 192]
    assert all(np.isfinite(float(r["intrinsic_reward_mean"])) for r in rows)
    state = torch.load(run.latest_checkpoint, weights_only=True)
    assert state["update"] == 3


def test_every_config_field_is_a_train_flag(capsys):
    import dataclasses

    from noisy_agents.cli import NOT_FLAGS, build_parser, config_from_args

    with pytest.raises(SystemExit):
        main(["train", "--help"])
    help_text = capsys.readouterr().out
    for spec in dataclasses.fields(TrainConfig):
        if spec.name not in NOT_FLAGS:
            assert "--" + spec.name.replace("_", "-") in help_text, spec.name
    argv = ["train", "--gamma-ext", "0.99", "--no-anneal-lr", "--ent-coef", "0.02", "--seed", "3"]
    config = config_from_args(build_parser().parse_args(argv))
    assert (config.gamma_ext, config.anneal_lr, config.ent_coef, config.seed) == (
        0.99,
        False,
        0.02,
        3,
    )


def test_help_options_lists_a_methods_options(capsys, error_line):
    assert main(["train", "--method", "rnd", "--help-options"]) == 0
    out = capsys.readouterr().out
    assert "predictor_proportion 1.0" in out and "init_steps           10000" in out
    assert main(["train", "--method", "rdn", "--help-options"]) == 2
    assert "did you mean rnd" in error_line()


@pytest.mark.slow
def test_a_run_ends_with_a_summary_and_the_next_commands(tmp_path, capsys):
    run_dir = tmp_path / "run"
    argv = [
        "train",
        *("--env", "Pong", "--num-envs", "2", "--rollout-steps", "32", "--steps", "192"),
        *("--reward-option", "collect_steps=64", "--reward-option", "encoder_dim=32"),
        *("--run-dir", str(run_dir), "--no-progress", "--torch-threads", "1"),
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "done: 192 steps in" in out and "steps/s" in out
    assert "phase 1 (sound clustering): 64 steps, then" in out
    assert f"noisy-agents evaluate {run_dir}" in out and f"--logdir {run_dir / 'tb'}" in out


def test_anneal_lr_decays_the_learning_rate_to_the_last_update(tmp_path):
    config = tiny_config(tmp_path, method="ppo", steps=128, anneal_lr=True)
    run = create_run(config.run_dir, config)
    trainer = Trainer(config, run)
    trainer.train()
    # Update 2 of 2 ran at (1 - 1/2) of the rate.
    assert trainer.optimizer.param_groups[0]["lr"] == pytest.approx(0.5 * config.learning_rate)


def test_presets_then_flags_then_options(tmp_path):
    from noisy_agents.cli import build_parser, config_from_args

    argv = ["train", "--preset", "paper-hard", "--num-envs", "4", "--reward-option", "epochs=2"]
    config = config_from_args(build_parser().parse_args(argv))
    assert config.steps == 4_000_000 and config.extrinsic  # from the preset
    assert (config.env, config.method) == ("Venture", "aep")  # its first env and method
    assert config.num_envs == 4  # a flag beats the preset's 32
    assert config.reward_options == {"epochs": 2}
    # A method's own overrides come with it (plain PPO needs no --extrinsic), flags still win.
    argv = ["train", "--preset", "paper-hard", "--method", "ppo", "--env", "Pitfall"]
    config = config_from_args(build_parser().parse_args(argv))
    assert (config.env, config.method, config.extrinsic) == ("Pitfall", "ppo", False)


def test_aep_phase_one_ends_early_when_clusters_stop_growing():
    from test_aep import SPEC, synthetic_batch

    from noisy_agents.rewards import make_reward
    from noisy_agents.rewards.aep.method import PREDICT

    aep = make_reward("aep", SPEC, torch.device("cpu"), patience_steps=200, encoder_dim=32)
    rng = np.random.default_rng(0)
    for _ in range(3):  # three sounds, all heard at once: no new cluster after the first batch
        batch = synthetic_batch(rng)
        aep.compute(batch)
        aep.update(batch)
    # Patience of 200 steps ran out in the second 128-step batch, long before 10,000 steps.
    assert aep.metrics()["phase"] == PREDICT and aep.collected_steps == 256


def test_every_run_records_its_code_libraries_and_machine(tmp_path):
    run = train(tiny_config(tmp_path, method="ppo", steps=64))
    provenance = run.provenance()
    source = Path(noisy_agents.__file__).parent
    head = subprocess.run(
        ["git", "-C", str(source), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    assert provenance["git_commit"] == (head or None)
    assert isinstance(provenance["git_dirty"], bool)
    assert provenance["packages"]["torch"] == torch.__version__
    assert {"ale-py", "gymnasium", "numpy"} <= set(provenance["packages"])
    assert provenance["cpu"] and provenance["precision"] == "float32"
    assert provenance["device"] == "cpu" and provenance["resumes"] == []
    assert provenance["warmup_steps"] == 0
    assert provenance["package_version"] == noisy_agents.__version__


@pytest.mark.slow
def test_the_next_line_suggests_the_event_gallery_only_to_a_run_that_has_events(tmp_path):
    from noisy_agents.experiments.aggregate import run_summary

    ppo = train(tiny_config(tmp_path / "ppo", method="ppo", steps=64))
    aep = train(tiny_config(tmp_path / "aep", method="aep", steps=128, reward_options=TINY_AEP))
    ppo_next = run_summary(ppo.path).splitlines()[-1]
    assert ppo_next.startswith(f"next: noisy-agents evaluate {ppo.path}")
    assert "noisy-agents events" not in ppo_next
    assert f"noisy-agents events {aep.path}" in run_summary(aep.path).splitlines()[-1]
    assert main(["events", str(aep.path)]) == 0  # what it suggests works
