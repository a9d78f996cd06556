"""Recorder: frames to an MP4 (imageio-ffmpeg, H.264) or a GIF (imageio), written atomically.

Frames go to a hidden temporary file beside the target and are renamed onto it only when the
recording closes cleanly, so an interrupted run never leaves a half-written video under the real name.
"""
import os
from pathlib import Path

import numpy as np

from edubiped.render.headless import RenderUnavailable

VALID_EXTENSIONS = (".mp4", ".gif")
MACRO_BLOCK = 16  # H.264 encoders want frame sizes divisible by 16


def check_video_path(path):
    """Raise a one-line ValueError unless path ends in a supported video extension."""
    extension = Path(path).suffix.lower()
    if extension not in VALID_EXTENSIONS:
        raise ValueError(
            f"cannot record to '{path}': unsupported extension '{extension or '(none)'}'; "
            f"use one of {', '.join(VALID_EXTENSIONS)}"
        )
    return extension


def pad_to_multiple(frame, multiple=MACRO_BLOCK):
    """Pad an (H, W, 3) frame at the bottom/right by repeating the edge, to sizes divisible by multiple."""
    height, width = frame.shape[:2]
    pad_h, pad_w = (-height) % multiple, (-width) % multiple
    if pad_h == 0 and pad_w == 0:
        return frame
    return np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)), mode="edge")


class Recorder:
    """Write (H, W, 3) uint8 frames to path (.mp4 or .gif) at fps frames per second.

    Use as a context manager; the file appears under its name when the block exits without error.
    """

    def __init__(self, path, fps=30):
        self.extension = check_video_path(path)
        try:
            import imageio.v2 as imageio

            if self.extension == ".mp4":
                import imageio_ffmpeg  # noqa: F401  (ships the ffmpeg binary imageio's FFMPEG writer runs)
        except ImportError as error:
            raise RenderUnavailable(f"recording {self.extension} needs {error.name}: "
                                    f"pip install 'edubiped[render]'") from None
        self.path = Path(path)
        self.fps = float(fps)
        self.frame_count = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Same directory, so the final rename is atomic; same extension, so the writer picks the format.
        self.temporary_path = self.path.with_name(f".{self.path.stem}.partial-{os.getpid()}{self.extension}")
        if self.extension == ".mp4":
            self._writer = imageio.get_writer(
                self.temporary_path, format="FFMPEG", fps=self.fps, codec="libx264", quality=7,
                macro_block_size=MACRO_BLOCK, pixelformat="yuv420p",
                # x264's default preset ("medium") took longer than rendering the frame; veryfast is
                # about 3x quicker for a slightly larger file.
                output_params=["-preset", "veryfast"],
            )
        else:
            # The pillow GIF writer takes the frame duration in milliseconds; loop=0 repeats forever.
            self._writer = imageio.get_writer(self.temporary_path, mode="I", duration=1000.0 / self.fps, loop=0)
        self._frame_shape = None

    def add(self, frame):
        """Append one frame; every frame must have the same size as the first."""
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] not in (3, 4):
            raise ValueError(f"a frame must be an (H, W, 3) uint8 array, got {frame.dtype} {frame.shape}")
        frame = frame[:, :, :3]
        if self.extension == ".mp4":
            frame = pad_to_multiple(frame)
        if self._frame_shape is None:
            self._frame_shape = frame.shape
        elif frame.shape != self._frame_shape:
            raise ValueError(f"frame size changed from {self._frame_shape} to {frame.shape}")
        self._writer.append_data(np.ascontiguousarray(frame))
        self.frame_count += 1

    def close(self):
        """Finish the file and move it onto its final name."""
        if self._writer is None:
            return
        self._writer.close()
        self._writer = None
        os.replace(self.temporary_path, self.path)

    def abort(self):
        """Stop without publishing: remove the temporary file."""
        if self._writer is not None:
            try:
                self._writer.close()
            finally:
                self._writer = None
                self.temporary_path.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, traceback):
        if exc_type is None:
            self.close()
        else:
            self.abort()
