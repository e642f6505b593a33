"""Write rendered frames to a video: MP4 through ffmpeg, GIF through Pillow, or PNG frames."""

from __future__ import annotations

import shutil
import struct
import subprocess
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def write_png(path: Path, frame: np.ndarray) -> None:
    """A minimal RGB PNG writer (no dependency beyond zlib)."""
    height, width, _ = frame.shape
    rows = b"".join(b"\x00" + frame[row].astype(np.uint8).tobytes() for row in range(height))

    def chunk(kind: bytes, payload: bytes) -> bytes:
        body = kind + payload
        return struct.pack(">I", len(payload)) + body + struct.pack(">I", zlib.crc32(body))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(rows, 6))
        + chunk(b"IEND", b"")
    )


def _write_mp4(path: Path, frames: Sequence[np.ndarray], fps: int, ffmpeg: str) -> None:
    height, width, _ = frames[0].shape
    command = [
        ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
        "-s", f"{width}x{height}", "-r", str(fps), "-i", "-",
        "-pix_fmt", "yuv420p", "-vcodec", "libx264", str(path),
    ]  # fmt: skip
    subprocess.run(command, input=b"".join(f.tobytes() for f in frames), check=True)


def _write_gif(path: Path, frames: Sequence[np.ndarray], fps: int) -> bool:
    try:
        from PIL import Image
    except ImportError:
        return False
    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=1000 // fps, loop=0)
    return True


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: int) -> Path:
    """Write ``frames`` to ``path``; returns what was written.

    ``.mp4`` needs ffmpeg on PATH and ``.gif`` needs Pillow; without them (or for any
    other name) the frames go to a folder of numbered PNGs named after ``path``.
    """
    if not frames:
        raise ValueError("no frames to write")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    suffix = target.suffix.lower()
    ffmpeg = shutil.which("ffmpeg")
    if suffix == ".mp4" and ffmpeg:
        _write_mp4(target, frames, fps, ffmpeg)
        return target
    if suffix == ".gif" and _write_gif(target, frames, fps):
        return target
    folder = target.with_suffix("") if suffix else target
    folder.mkdir(parents=True, exist_ok=True)
    for index, frame in enumerate(frames):
        write_png(folder / f"frame_{index:04d}.png", frame)
    return folder
