"""A vector env cut into shards that step at the same time: one in this process, the rest in one
worker process each.

On a machine with few cores the trainer's main process would otherwise sit idle while the
emulators run. Gymnasium's ``AsyncVectorEnv`` gives every env its own process and leaves the main
one waiting; here the main process steps its own shard while each worker steps a
``SyncVectorEnv`` of its shard, so an 8-env rollout on 2 cores needs one extra process, not eight.
Measured on this 2-core machine, PPO rollouts (policy inference plus stepping, Frostbite, 8 envs):
``SyncVectorEnv`` 512-594 steps/s, two shards 712-777, gymnasium's ``AsyncVectorEnv`` about 623
(``benchmarks/bench_envs.py`` has the env-only numbers). That needs passive OpenMP waits (see
``noisy_agents/__init__.py``): with spinning threads two shards fell to 476-537.

Every shard is a ``SyncVectorEnv`` with the same autoreset mode, and env ``i`` gets the seed it
would get in one ``SyncVectorEnv`` (``seed + i``, or the ``i``-th of a list): for the same
actions, the same episodes.

Observations travel through shared memory (``shared_memory=True``, the default, as gymnasium's
``AsyncVectorEnv`` offers): each worker writes its shard's batch into its slice of one buffer, and
only rewards, flags and infos are pickled (``benchmarks/bench_sharded.py`` measures both ways).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import multiprocessing
import signal
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import (
    CloudpickleWrapper,
    batch_space,
    create_shared_memory,
    read_from_shared_memory,
)
from typing_extensions import override

#: Seconds a worker may take to answer before the run stops with an error instead of hanging.
WORKER_TIMEOUT = 300.0


def _die_with_parent() -> None:
    """Ask Linux to send this process SIGTERM when its parent dies (even by ``kill -9``)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: the closed pipe end below still ends the worker at its next recv


def _step_shard(
    connection: Connection,
    parent_end: Connection,
    env_fns: CloudpickleWrapper,
    autoreset_mode: AutoresetMode,
    shared: tuple[Any, gym.Space, int, slice] | None,
) -> None:
    """Worker loop: build the shard, then answer ``(command, argument)`` messages.

    With ``shared`` (the buffer, the single observation space, the number of envs and this
    shard's slice), observations are written there and sent as ``None``.
    """
    _die_with_parent()
    # A forked worker inherits the main process's end of its pipe: closed here, the main
    # process's death reaches the worker as end-of-file.
    parent_end.close()
    envs = None
    try:
        envs = SyncVectorEnv(env_fns.fn, autoreset_mode=autoreset_mode, copy=False)
        views = None
        if shared is not None:
            buffer, space, num_envs, rows = shared
            views = _rows(read_from_shared_memory(space, buffer, num_envs), rows)
        connection.send(("ok", None))
        while True:
            command, argument = connection.recv()
            if command == "step":
                observations, *rest = envs.step(argument)
                connection.send(("ok", (_deliver(observations, views), *rest)))
            elif command == "reset":
                observations, info = envs.reset(**argument)
                connection.send(("ok", (_deliver(observations, views), info)))
            elif command in ("call", "set_attr"):
                connection.send(_attribute_access(envs, command, argument))
            elif command == "close":
                break
    except (KeyboardInterrupt, EOFError):
        pass  # the main process is going away; it handles the interrupt
    except Exception as exc:  # noqa: BLE001 - sent to the main process, raised there
        connection.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
    finally:
        if envs is not None:
            envs.close()
        connection.close()


def _attribute_access(envs: SyncVectorEnv, command: str, argument: Any) -> tuple[str, Any]:
    """The answer to a ``call`` or ``set_attr``: its result, or the exception it raised (which
    the main process raises; the worker goes on)."""
    try:
        if command == "call":
            name, args, kwargs = argument
            return "ok", envs.call(name, *args, **kwargs)
        envs.set_attr(*argument)
        return "ok", None
    except Exception as exc:  # noqa: BLE001 - raised in the main process
        return "raise", exc


class ShardedVectorEnv(VectorEnv):
    """``len(env_fns)`` envs in ``num_shards`` shards of near-equal size stepped concurrently:
    shard 0 in this process, every other one in its own worker process."""

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        num_shards: int,
        autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP,
        context: str | None = None,
        timeout: float = WORKER_TIMEOUT,
        shared_memory: bool = True,
    ) -> None:
        if not 1 <= num_shards <= len(env_fns):
            raise ValueError(f"num_shards must be in [1, {len(env_fns)}], got {num_shards}")
        bounds = np.linspace(0, len(env_fns), num_shards + 1).round().astype(int)
        self.shard_starts = bounds[:-1].tolist()
        self.shard_sizes = np.diff(bounds).tolist()
        # The local shard first: a bad env option then fails here, before any worker starts.
        # copy=False: step() concatenates the shards' observations into new arrays anyway.
        self.local = SyncVectorEnv(
            env_fns[: self.shard_sizes[0]], autoreset_mode=autoreset_mode, copy=False
        )
        ctx = multiprocessing.get_context(context)
        self.timeout = timeout
        space, num_envs = self.local.single_observation_space, len(env_fns)
        buffer = create_shared_memory(space, num_envs, ctx) if shared_memory else None
        #: The batch of observations every shard writes into (``None``: they are pickled).
        self._shared = read_from_shared_memory(space, buffer, num_envs) if shared_memory else None
        self._connections: list[Connection] = []
        self._processes: list[multiprocessing.process.BaseProcess] = []
        try:
            for start, size in zip(self.shard_starts[1:], self.shard_sizes[1:], strict=True):
                ours, theirs = ctx.Pipe()
                fns = CloudpickleWrapper(list(env_fns[start : start + size]))
                shared = (buffer, space, num_envs, slice(start, start + size))
                process = ctx.Process(
                    target=_step_shard,
                    args=(theirs, ours, fns, autoreset_mode, shared if shared_memory else None),
                    daemon=True,
                )
                process.start()
                theirs.close()
                self._connections.append(ours)
                self._processes.append(process)
            for connection in self._connections:
                self._receive(connection)
        except BaseException:
            self.close_extras()  # no worker outlives a failed construction
            raise

        self.num_envs = len(env_fns)
        self.single_observation_space = self.local.single_observation_space
        self.single_action_space = self.local.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**self.local.metadata, "autoreset_mode": autoreset_mode}
        self.render_mode = self.local.render_mode
        self.spec = self.local.spec

    @override
    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        seeds = self._shard_seeds(seed)
        for connection, shard_seed in zip(self._connections, seeds[1:], strict=True):
            connection.send(("reset", {"seed": shard_seed, "options": options}))
        parts = [self.local.reset(seed=seeds[0], options=options)]
        parts += [self._receive(connection) for connection in self._connections]
        observations, infos = zip(*parts, strict=True)
        return self._batch(observations), _merge_vector_infos(infos, self.shard_sizes)

    @override
    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        actions = np.asarray(actions)
        for connection, start, size in zip(
            self._connections, self.shard_starts[1:], self.shard_sizes[1:], strict=True
        ):
            connection.send(("step", actions[start : start + size]))
        parts = [self.local.step(actions[: self.shard_sizes[0]])]
        parts += [self._receive(connection) for connection in self._connections]
        observations, rewards, terminations, truncations, infos = zip(*parts, strict=True)
        return (
            self._batch(observations),
            np.concatenate(rewards),
            np.concatenate(terminations),
            np.concatenate(truncations),
            _merge_vector_infos(infos, self.shard_sizes),
        )

    @override
    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        for connection in self._connections:
            connection.send(("call", (name, args, kwargs)))
        answers = [_attribute_access(self.local, "call", (name, args, kwargs))]
        answers += [self._receive(connection, answered=True) for connection in self._connections]
        return tuple(result for part in _results(answers) for result in part)

    @override
    def get_attr(self, name: str) -> tuple[Any, ...]:
        return self.call(name)

    @override
    def set_attr(self, name: str, values: list[Any] | tuple[Any, ...] | Any) -> None:
        if not isinstance(values, list | tuple):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"set_attr needs {self.num_envs} values, got {len(values)}")
        parts = [
            list(values[start : start + size])
            for start, size in zip(self.shard_starts, self.shard_sizes, strict=True)
        ]
        for connection, part in zip(self._connections, parts[1:], strict=True):
            connection.send(("set_attr", (name, part)))
        answers = [_attribute_access(self.local, "set_attr", (name, parts[0]))]
        answers += [self._receive(connection, answered=True) for connection in self._connections]
        _results(answers)

    @override
    def close_extras(self, **kwargs: Any) -> None:
        for connection in self._connections:
            with contextlib.suppress(BrokenPipeError, OSError):  # that worker already exited
                connection.send(("close", None))
        for process in self._processes:
            process.join(timeout=5)
            if process.is_alive():
                process.terminate()
                process.join()  # reaped: no zombie
        for connection in self._connections:
            connection.close()
        self.local.close()

    # ----------------------------------------------------------------------------- helpers
    def _batch(self, observations: Sequence[Any]) -> Any:
        """One batch from the shards' parts: the shared buffer (the workers wrote theirs, the
        local shard's is copied in) copied out, or the pickled parts concatenated."""
        if self._shared is None:
            return _concatenate(observations)
        _deliver(observations[0], _rows(self._shared, slice(0, self.shard_sizes[0])))
        return _copy(self._shared)

    def _shard_seeds(self, seed: int | Sequence[int] | None) -> list[Any]:
        if seed is None:
            return [None] * len(self.shard_sizes)
        if isinstance(seed, int):
            return [seed + start for start in self.shard_starts]
        seeds = list(seed)
        return [
            seeds[start : start + size]
            for start, size in zip(self.shard_starts, self.shard_sizes, strict=True)
        ]

    def _receive(self, connection: Connection, answered: bool = False) -> Any:
        """The worker's payload; with ``answered``, its ``(status, payload)`` answer to a
        ``call`` or ``set_attr``."""
        if not connection.poll(self.timeout):
            raise RuntimeError(
                f"an env worker process gave no answer in {self.timeout:.0f} s; it hangs or is "
                "stopped (resume the run from its last checkpoint)"
            )
        try:
            status, payload = connection.recv()
        except EOFError:
            raise RuntimeError("an env worker process died; see its output above") from None
        if status == "error":
            raise RuntimeError(f"an env worker process failed: {payload}")
        return (status, payload) if answered else payload


def _results(answers: Sequence[tuple[str, Any]]) -> list[Any]:
    """The shards' results, once every shard has answered; the first exception is raised."""
    for status, payload in answers:
        if status == "raise":
            raise payload
    return [payload for _, payload in answers]


def _rows(batch: Any, rows: slice) -> Any:
    """Views of ``rows`` of a batched observation (dicts and tuples of arrays, or an array)."""
    if isinstance(batch, dict):
        return {key: _rows(value, rows) for key, value in batch.items()}
    if isinstance(batch, tuple):
        return tuple(_rows(value, rows) for value in batch)
    return batch[rows]


def _deliver(observations: Any, views: Any) -> Any:
    """Write ``observations`` into ``views`` and return ``None``; without views, return them."""
    if views is None:
        return observations
    if isinstance(views, dict):
        for key, view in views.items():
            _deliver(observations[key], view)
    elif isinstance(views, tuple):
        for part, view in zip(observations, views, strict=True):
            _deliver(part, view)
    else:
        np.copyto(views, observations)
    return None


def _copy(batch: Any) -> Any:
    if isinstance(batch, dict):
        return {key: _copy(value) for key, value in batch.items()}
    if isinstance(batch, tuple):
        return tuple(_copy(value) for value in batch)
    return batch.copy()


def _concatenate(parts: Sequence[Any]) -> Any:
    """Batched observations of consecutive shards as one batch (dicts of arrays or arrays)."""
    if isinstance(parts[0], dict):
        return {key: _concatenate([part[key] for part in parts]) for key in parts[0]}
    if isinstance(parts[0], tuple):
        return tuple(_concatenate(items) for items in zip(*parts, strict=True))
    return np.concatenate(parts)


def _merge_vector_infos(infos: Sequence[dict[str, Any]], sizes: Sequence[int]) -> dict[str, Any]:
    """Gymnasium vector infos of consecutive shards as the infos of one vector env.

    Each key ``k`` comes with its mask ``_k``; where a shard lacks ``k`` its part is filled as
    ``VectorEnv._add_info`` fills it (zeros, or None for objects) and masked out.
    """
    keys = dict.fromkeys(key for info in infos for key in info if not key.startswith("_"))
    merged: dict[str, Any] = {}
    for key in keys:
        present = [np.asarray(info[key]) for info in infos if key in info]
        if isinstance(next(info[key] for info in infos if key in info), dict):
            merged[key] = _merge_vector_infos([info.get(key, {}) for info in infos], sizes)
        else:
            dtype = np.result_type(*present)
            parts = [
                np.asarray(info[key], dtype) if key in info else _blank(size, dtype)
                for info, size in zip(infos, sizes, strict=True)
            ]
            merged[key] = np.concatenate(parts)
        merged[f"_{key}"] = np.concatenate(
            [
                np.asarray(info.get(f"_{key}", np.full(size, key in info)), dtype=bool)
                for info, size in zip(infos, sizes, strict=True)
            ]
        )
    return merged


def _blank(size: int, dtype: np.dtype) -> np.ndarray:
    return np.full(size, None, dtype=object) if dtype.kind == "O" else np.zeros(size, dtype)
