"""Writing videos with a sound track, through the ffmpeg binary that imageio-ffmpeg ships."""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from noisy_agents.atomic import replaced_file
from noisy_agents.audio.wav import write_wav
from noisy_agents.errors import UserError


class RecordingError(UserError):
    """ffmpeg could not write the video (bad path, full disk, broken ffmpeg)."""


def _ffmpeg_exe() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def write_video(
    path: str | Path,
    frames: Sequence[np.ndarray],
    audio: np.ndarray,
    sample_rate: int,
    fps: float,
) -> Path:
    """Write ``frames`` (each ``(H, W, 3)`` uint8 RGB) and mono ``audio`` as an H.264/AAC MP4.

    The video lasts ``len(frames) / fps`` seconds; audio longer than that is cut, shorter is padded
    with silence. Raises :class:`RecordingError` with ffmpeg's last message if ffmpeg fails.
    """
    path = Path(path)
    if len(frames) == 0:
        raise UserError("write_video needs at least one frame")
    height, width = frames[0].shape[:2]
    if any(f.shape != (height, width, 3) or f.dtype != np.uint8 for f in frames):
        raise UserError(f"write_video needs frames that are all ({height}, {width}, 3) uint8 RGB")
    if fps <= 0 or sample_rate <= 0:
        raise UserError(
            f"fps and sample_rate must be positive, got fps={fps}, sample_rate={sample_rate}"
        )
    audio = np.asarray(audio, dtype=np.float32).reshape(-1)
    n_audio = round(len(frames) / fps * sample_rate)
    audio = np.pad(audio[:n_audio], (0, max(0, n_audio - audio.shape[0])))
    if path.is_dir():
        raise RecordingError(f"cannot write the video {path}: it is a directory; name a file")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(
            f"cannot create the folder for {path} ({exc.strerror}); pick another path"
        ) from exc
    with replaced_file(path) as partial, tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "sound.wav"
        write_wav(wav, audio, sample_rate)
        command = [
            _ffmpeg_exe(),
            "-y",
            "-hide_banner",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{width}x{height}",
            "-r",
            f"{fps}",
            "-i",
            "pipe:0",
            "-i",
            str(wav),
            # H.264 in yuv420p needs even sides; pad by one pixel where a side is odd.
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-crf",
            "20",
            "-c:a",
            "aac",
            "-b:a",
            "128k",
            "-shortest",
            "-movflags",
            "+faststart",
            "-f",
            "mp4",
            # ffmpeg's file protocol and an absolute path: never read as an option ("-x") or
            # another protocol ("pipe:1", "http://...").
            f"file:{partial.resolve()}",
        ]
        video = b"".join(np.ascontiguousarray(f).tobytes() for f in frames)
        try:
            result = subprocess.run(command, input=video, capture_output=True, check=False)
        except OSError as exc:
            raise RecordingError(f"could not run ffmpeg ({exc}); reinstall imageio-ffmpeg") from exc
        if result.returncode != 0:
            lines = result.stderr.decode(errors="replace").strip().splitlines()
            last = lines[-1] if lines else f"exit status {result.returncode}"
            raise RecordingError(
                f"ffmpeg could not write {path}: {last}; check the path is writable"
            )
    return path
