"""--track wandb, offline: the same scalars as TensorBoard, the config and provenance, audio."""

from __future__ import annotations

import json
import struct
import time

import pytest
from rollouts import TINY_AEP, tiny_config, train

from noisy_agents.errors import UserError
from noisy_agents.tracking import WANDB_ID_FILE, make_tracker

wandb = pytest.importorskip("wandb")
from wandb.proto import wandb_internal_pb2  # noqa: E402

#: W&B's run log (LevelDB's log format): a 7-byte file header, then 32 KiB blocks of records,
#: each a 7-byte header (CRC, length, kind) and data; kinds 1 (whole) or 2-4 (first, middle,
#: last piece). wandb >= 0.19 writes it from Go and ships no Python reader, so the test reads it.
FILE_HEADER, RECORD_HEADER, BLOCK = 7, 7, 32_768


def records(run_dir):
    """Every record of the offline W&B run's log, by type."""
    (log,) = run_dir.glob("wandb/offline-run-*/run-*.wandb")
    raw = log.read_bytes()
    found: dict[str, list] = {}
    position, pending = FILE_HEADER, b""
    while position + RECORD_HEADER <= len(raw):
        left = BLOCK - position % BLOCK
        if left < RECORD_HEADER:  # a block's tail too short for a header is padding
            position += left
            continue
        _, length, kind = struct.unpack("<IHB", raw[position : position + RECORD_HEADER])
        if kind == 0:
            break
        start = position + RECORD_HEADER
        pending += raw[start : start + length]
        position = start + length
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            pending = b""
            which = record.WhichOneof("record_type")
            found.setdefault(which, []).append(getattr(record, which))
    return found


def test_an_offline_wandb_run_holds_the_scalars_config_provenance_and_clips(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    config = tiny_config(
        tmp_path, steps=128, checkpoint_every=1, reward_options=TINY_AEP, track="wandb"
    )
    run = train(config)
    # W&B's service process writes the log: wait for its last record.
    deadline = time.monotonic() + 60
    while "exit" not in (found := records(run.path)) and time.monotonic() < deadline:
        time.sleep(0.2)
    history = [
        {item.key or item.nested_key[0]: json.loads(item.value_json) for item in h.item}
        for h in found["history"]
    ]
    scalars = [row for row in history if "sps" in row]
    logged = run.metrics_log().rows()
    assert [row["global_step"] for row in scalars] == [int(r["global_step"]) for r in logged]
    for row, csv_row in zip(scalars, logged, strict=True):
        assert row["phase"] == float(csv_row["phase"])
        # metrics.csv keeps 6 significant digits.
        assert row["intrinsic_reward_mean"] == pytest.approx(
            float(csv_row["intrinsic_reward_mean"]), rel=1e-5
        )
    # TensorBoard's audio tab: each periodic checkpoint's top clips and AEP's event clips.
    audio = {key for row in history for key in row if key.startswith(("heard/", "events/"))}
    assert {f"heard/top_intrinsic_{rank}" for rank in range(3)} <= audio
    assert {f"events/{p.stem}" for p in (run.events / "clips").glob("*.wav")} <= audio
    (wandb_run,) = found["run"]
    saved = {item.key: json.loads(item.value_json) for item in wandb_run.config.update}
    assert saved["method"] == "aep" and saved["provenance"]["warmup_steps"] == 0
    assert (run.path / WANDB_ID_FILE).read_text().strip() == wandb_run.run_id


def test_an_unknown_tracker_is_one_error(tmp_path):
    with pytest.raises(UserError, match="--track must be one of none, wandb"):
        tiny_config(tmp_path, track="tensorboardX").validate()
    with pytest.raises(UserError, match="--track must be one of"):
        make_tracker("mlflow", tmp_path, {}, {})
