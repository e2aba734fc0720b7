"""A video's frames on all cores: contiguous blocks of frames rendered by spawned worker
processes, each with its own renderer, put back in order for the one encoder
(:func:`fuzzyctl.outputs.render.render_video`).
"""

from __future__ import annotations

import contextlib
import numbers
import os
from collections.abc import Iterator
from typing import TYPE_CHECKING

from fuzzyctl.outputs.gl import RenderingUnavailableError, ensure_gl_backend

# Select headless EGL before mujoco loads, if nobody chose a backend yet. When mujoco is
# already loaded with an unusable backend, make_renderer raises the explanation at render.
with contextlib.suppress(RenderingUnavailableError):
    ensure_gl_backend()

import numpy as np  # noqa: E402

from fuzzyctl.errors import ConfigError  # noqa: E402

if TYPE_CHECKING:  # render imports this module
    from fuzzyctl.outputs.render import _Video


MIN_FRAMES_PER_WORKER = 24
"""A video is split over at most ``frames // MIN_FRAMES_PER_WORKER`` processes, so one of
fewer than twice this (1.6 s at 30 fps) renders in-process: starting a pool (spawn, imports,
each worker's OpenGL context and shader compiles, about 1 to 2 s) costs what two workers
save on some 20 to 30 frames (llvmpipe, 2 cores; per-frame cost barely depends on size)."""

BLOCK_FRAMES = 8
"""Frames per task sent to a worker: contiguous blocks, handed out in order, a few in flight
per worker, so the parent encodes while the workers render and memory stays bounded."""

START_METHOD = "spawn"
"""Worker start method: a fork would copy this process's OpenGL/EGL state."""

_WORKER: dict = {}  # in a worker process: the video it renders, opened at its first block


def _worker_init(video: _Video) -> None:
    # Only stores the video: an initializer that raises leaves a broken pool and no message,
    # so the OpenGL setup waits for the first block (whose error then comes back).
    _WORKER["video"] = video
    # One software-rasteriser thread per process: the pool already has one process per
    # core, and llvmpipe's own threads would only contend with the other workers.
    os.environ.setdefault("LP_NUM_THREADS", "1")


def _worker_block(start: int, stop: int) -> np.ndarray:
    video = _WORKER["video"]
    if video._renderer is None:
        video.__enter__()  # kept open: the process's exit releases the OpenGL context
    return np.stack([video.frame(k) for k in range(start, stop)])


def _worker_count(workers: int | None, frames: int) -> int:
    """Processes to use for ``frames`` frames: ``workers`` (None = every CPU), fewer for a
    short video, and 1 inside a daemonic process (which cannot start children)."""
    import multiprocessing

    if workers is None:
        workers = os.cpu_count() or 1
    elif isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1 or None (every CPU), "
                          f"got {workers!r}")
    if multiprocessing.current_process().daemon:
        return 1
    return max(1, min(int(workers), frames // MIN_FRAMES_PER_WORKER))


def _terminate(pool: object) -> None:
    """Stop a ProcessPoolExecutor now: cancel what has not started, kill its workers."""
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    processes = list((getattr(pool, "_processes", None) or {}).values())  # before shutdown
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(5)


def _pool_frames(video: _Video, workers: int, bar) -> Iterator[np.ndarray]:
    """The frames of ``video`` rendered by ``workers`` spawned processes, yielded in order."""
    import multiprocessing
    from collections import deque
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    count = len(video)
    blocks = iter([(start, min(start + BLOCK_FRAMES, count))
                   for start in range(0, count, BLOCK_FRAMES)])
    context = multiprocessing.get_context(START_METHOD)
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_init,
                               initargs=(video,))
    pending: deque = deque()
    block = None

    def submit() -> None:
        frames = next(blocks, None)
        if frames is not None:
            pending.append((frames, pool.submit(_worker_block, *frames)))

    try:
        for _ in range(3 * workers):
            submit()
        while pending:
            block, future = pending.popleft()
            try:
                chunk = future.result()
            except BrokenProcessPool:
                raise
            except Exception as error:
                error.add_note(f"(raised in a render worker process, rendering frames "
                               f"{block[0]}..{block[1] - 1}; workers=1 renders in this "
                               "process)")
                raise
            submit()
            bar.update(len(chunk))
            yield from chunk
    except BrokenProcessPool as error:
        _terminate(pool)
        where = "" if block is None else f" while rendering frames {block[0]}..{block[1] - 1}"
        raise RuntimeError(
            f"a render worker process died{where} (a crash, or killed, e.g. out of memory; "
            "its stderr may say more); workers=1 renders in this process") from error
    except BaseException:  # an error, KeyboardInterrupt, or the consumer closing early
        _terminate(pool)
        raise
    pool.shutdown(wait=True)
