"""Envs that can be brought back to where they stood: the exact resume of a run.

An emulator's saved state is not always its whole state: ale-py 0.12.1's ``cloneState`` keeps
the TIA's sound registers but not its sound generator's counters, so a restored game plays other
clips (``benchmarks/ale_state_audio.py``: on 7-96 of 100 steps), and only ``loadROM`` resets
them. Replaying is exact where restoring is not: :class:`ReplayableEpisodes` starts a *segment*
with a seeded reset, keeps every action and reset since then, and a fresh env given that record
plays it again through the same wrappers, which rebuilds all their state (frame stacks, no-op
and sticky-action generators, time limits, episode statistics, ringing impact sounds) by the
code that built it.

A segment ends at the first episode start after :data:`SEGMENT_STEPS` agent steps, so a replay
is at most that many steps plus an episode, and an Atari game reloads its ROM (many times the
cost of a plain reset: ``BENCHMARKS.md``) once per segment rather than once per episode.

ViZDoom replays its images but not quite its sound (its OpenAL mixer carries state across
episodes), so Doom envs say ``metadata["not_replayable"]`` and a resumed Doom run plays fresh
episodes.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from typing_extensions import override

#: Agent steps after which the next episode starts a new segment (with its own seed).
SEGMENT_STEPS = 5_000
#: A segment with more steps than this (an env whose episodes never end) stops being recorded:
#: its replay would take too long, and its record would fill the checkpoints.
MAX_RECORDED_STEPS = 20 * SEGMENT_STEPS
#: A reset in a segment's history (actions are >= 0).
RESET = -1


def segment_seed(seed: int, segment: int) -> int:
    """The reset seed of segment ``segment`` of an env seeded with ``seed``: ``seed`` itself for
    the first, so that an env's first episodes are those its seed always gave."""
    if segment == 0:
        return seed
    return int(np.random.SeedSequence(seed, spawn_key=(segment,)).generate_state(1)[0])


def is_record(record: Any, num_actions: int) -> bool:
    """Whether ``record`` is a :attr:`ReplayableEpisodes.replay_record` of an env with
    ``num_actions`` actions (a checkpoint's records are checked before any env replays them)."""
    if not isinstance(record, dict) or set(record) != {"seed", "segment", "history"}:
        return False
    seed, segment, history = record["seed"], record["segment"], record["history"]
    return (
        all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in (seed, segment))
        and isinstance(history, list)
        and all(isinstance(item, int) and RESET <= item < num_actions for item in history)
    )


class ReplayableEpisodes(gym.Wrapper):
    """Keep what it takes to play this env's recent history again, and play it on request.

    :attr:`replay_record` is ``{"seed", "segment", "history"}``: the seed the env was reset with,
    how many segments it has started since, and the actions (``RESET`` for a reset) of the
    current segment. Assigning a record makes the next ``reset()`` replay it: that reset returns
    the observation and info that the recorded env returned last. Resets with ``options`` cannot
    be replayed (the record is ``None`` until the next segment starts), nor can a segment longer
    than :data:`MAX_RECORDED_STEPS`, nor an env whose ``metadata["not_replayable"]`` says why
    not (its record is always ``None``).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._seed: int | None = None
        self._segment = 0
        self._history: list[int] | None = []
        self._steps = 0
        self._pending: dict[str, Any] | None = None

    @property
    def replay_record(self) -> dict[str, Any] | None:
        """The current segment's record (plain Python values); ``None``: not replayable."""
        if self._seed is None or self._history is None or "not_replayable" in self.metadata:
            return None
        return {"seed": self._seed, "segment": self._segment, "history": list(self._history)}

    @replay_record.setter
    def replay_record(self, record: dict[str, Any] | None) -> None:
        self._pending = record

    @override
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if self._pending is not None:
            record, self._pending = self._pending, None
            return self._replay(record)
        if seed is not None:
            self._seed, self._segment = int(seed), 0
            return self._start_segment(options)
        if self._seed is None:
            self._seed = int(np.random.SeedSequence().generate_state(1)[0])
            return self._start_segment(options)
        if self._steps >= SEGMENT_STEPS:
            self._segment += 1
            return self._start_segment(options)
        if options is not None:
            self._history = None
        elif self._history is not None:
            self._history.append(RESET)
        return self.env.reset(options=options)

    @override
    def step(self, action):
        if self._history is not None:
            self._history.append(int(action))
            if self._steps >= MAX_RECORDED_STEPS:
                self._history = None
        self._steps += 1
        return self.env.step(action)

    def _start_segment(self, options: dict[str, Any] | None):
        assert self._seed is not None
        self._history = [] if options is None else None
        self._steps = 0
        return self.env.reset(seed=segment_seed(self._seed, self._segment), options=options)

    def _replay(self, record: dict[str, Any]):
        self._seed, self._segment = int(record["seed"]), int(record["segment"])
        observation, info = self._start_segment(None)
        for item in record["history"]:
            if item == RESET:
                observation, info = self.reset()
            else:
                observation, _, _, _, info = self.step(item)
        return observation, info
