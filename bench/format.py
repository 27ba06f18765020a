"""``auscult bench format``: sustained session-file write and read throughput.

The write path is the recorder's: two encoder threads (PNG depth, JPEG colour; OpenCV releases
the GIL) feed one writer thread (the main thread here) that serialises CDR, builds lz4 chunks and
writes them; the file is fsync'd before the clock stops. Content is synthetic but camera-like
(``formats.synthetic``): a 1024x768 depth image of a torso-like surface with L515-like noise,
dropouts and flying pixels, and a 1280x720 skin-and-fabric colour image with marker dots; eight
different frames are cycled so the codecs never see a repeat in a row.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Final

import numpy as np
import numpy.typing as npt

from formats.console import console
from formats.errors import AuscultError
from formats.images import encode_color, encode_depth
from formats.metadata import ClockAnchor, SessionInfo, SessionKind
from formats.reader import SessionReader
from formats.samples import EncodedImage
from formats.synthetic import body_depth_mm, textured_color
from formats.topics import COLOR_JPEG_FORMAT, COMPRESSED_DEPTH_FORMAT, Frames
from formats.writer import SessionWriter

if TYPE_CHECKING:
    from formats.compression import Compression

TARGET_PAIRS_PER_S: Final = 45.0
"""1.5x the L515's 30 fps (issue 2)."""
CAMERA_FPS: Final = 30.0
_DISTINCT_FRAMES: Final = 8
_IN_FLIGHT: Final = 6


def run_format(
    *,
    pairs: int,
    runs: int,
    threads: int,
    compression: Compression,
    out: Path | None,
) -> None:
    """What ``auscult bench format`` runs (its options and their help: :mod:`bench.cli`)."""
    if not 1 <= threads <= 2:
        raise AuscultError(f"--threads must be 1 or 2 (the rig budget), got {threads}")
    if pairs < 10 or runs < 1:
        raise AuscultError(f"need --pairs >= 10 and --runs >= 1, got {pairs} and {runs}")
    console.print(
        f"content: {_DISTINCT_FRAMES} synthetic frame pairs (1024x768 torso depth with L515-like "
        "noise, 1280x720 textured colour), cycled"
    )
    rng = np.random.default_rng(0)
    depth = [body_depth_mm(1024, 768, rng) for _ in range(_DISTINCT_FRAMES)]
    color = [textured_color(1280, 720, rng) for _ in range(_DISTINCT_FRAMES)]
    folder = Path(tempfile.mkdtemp(prefix="auscult-bench-")) if out is None else out
    folder.mkdir(parents=True, exist_ok=True)
    results: list[_Run] = []
    read_fps, read_mb_s = [], []
    for run in range(runs):
        path = folder / f"bench-{os.getpid()}-{run}.mcap"
        result = _write_run(
            path, depth=depth, color=color, pairs=pairs, threads=threads, compression=compression
        )
        rfps, rmb = _read_run(path, pairs)
        results.append(result)
        read_fps.append(rfps)
        read_mb_s.append(rmb)
        console.print(
            f"run {run + 1}: write {result.pairs_per_s:.1f} pairs/s ({result.cpu_ms:.1f} ms "
            f"CPU/pair, writer thread {result.writer_ms:.1f}), read+decode {rfps:.1f} pairs/s, "
            f"raw read {rmb:.0f} MB/s"
        )
        if out is None:
            path.unlink()
    w = statistics.median(r.pairs_per_s for r in results)
    cpu_ms = statistics.median(r.cpu_ms for r in results)
    size = statistics.median(r.size for r in results)
    mb_per_min = size / pairs * CAMERA_FPS * 60 / 1e6
    verdict = "[green]meets[/]" if w >= TARGET_PAIRS_PER_S else "[red]misses[/]"
    console.print(f"[bold]medians of {runs} run(s)[/], {threads} encoder thread(s), {compression}:")
    console.print(
        f"  write: {w:.1f} frame pairs/s ({verdict} the >= {TARGET_PAIRS_PER_S:.0f} target, "
        f"{w / TARGET_PAIRS_PER_S:.2f}x)"
    )
    console.print(
        f"  CPU:   {cpu_ms:.1f} ms per pair "
        f"(writer thread {statistics.median(r.writer_ms for r in results):.1f} ms), "
        f"i.e. {os.cpu_count() or 1} idle core(s) would sustain "
        f"{(os.cpu_count() or 1) * 1e3 / cpu_ms:.0f} pairs/s; the wall-clock figure above "
        "also reflects other load on the machine"
    )
    console.print(
        f"  read:  {statistics.median(read_fps):.1f} pairs/s decoded to arrays, "
        f"{statistics.median(read_mb_s):.0f} MB/s of encoded frames"
    )
    console.print(
        f"  size:  {size / pairs / 1e3:.0f} kB per pair = "
        f"{mb_per_min:.0f} MB per minute of recording at {CAMERA_FPS:.0f} fps"
    )


def _encode(depth: npt.NDArray[np.uint16], color: npt.NDArray[np.uint8]) -> tuple[bytes, bytes]:
    return encode_depth(depth), encode_color(color)


@dataclass(frozen=True)
class _Run:
    pairs_per_s: float
    cpu_ms: float
    """Process CPU per pair: encoders + writer + everything else."""
    writer_ms: float
    """CPU of the writer thread per pair (CDR, chunks, lz4, CRCs, file writes)."""
    size: int


def _write_run(
    path: Path,
    *,
    depth: list[npt.NDArray[np.uint16]],
    color: list[npt.NDArray[np.uint8]],
    pairs: int,
    threads: int,
    compression: Compression,
) -> _Run:
    """Throughput, CPU and size of one run, fsync included."""
    clock = ClockAnchor.now()
    info = SessionInfo(
        session_id="bench",
        subject_id="S000",
        operator="bench",
        kind=SessionKind.IMPORT,
        created_ns=clock.wall_time_ns,
        software_version="bench",
    )
    start_wall, start_cpu, start_writer = (
        time.perf_counter(),
        time.process_time(),
        time.thread_time(),
    )
    with (
        ThreadPoolExecutor(max_workers=threads) as pool,
        SessionWriter(path, session=info, clock=clock, compression=compression) as writer,
    ):
        pending: deque[tuple[int, Future[tuple[bytes, bytes]]]] = deque()
        for i in range(pairs + _IN_FLIGHT):
            if i < pairs:
                k = i % _DISTINCT_FRAMES
                pending.append((i, pool.submit(_encode, depth[k], color[k])))
            if len(pending) > _IN_FLIGHT or (i >= pairs and pending):
                n, future = pending.popleft()
                depth_png, color_jpeg = future.result()
                stamp = clock.wall_time_ns + round(n * 1e9 / CAMERA_FPS)
                log = time.time_ns()
                writer.write_encoded_depth(EncodedImage(
                    stamp_ns=stamp, log_time_ns=log, frame_id=Frames.DEPTH_OPTICAL,
                    format=COMPRESSED_DEPTH_FORMAT, data=depth_png, frame_number=n,
                ))  # fmt: skip
                writer.write_encoded_color(EncodedImage(
                    stamp_ns=stamp, log_time_ns=log, frame_id=Frames.COLOR_OPTICAL,
                    format=COLOR_JPEG_FORMAT, data=color_jpeg, frame_number=n,
                ))  # fmt: skip
    with path.open("rb+") as fh:
        os.fsync(fh.fileno())
    wall = time.perf_counter() - start_wall
    cpu = time.process_time() - start_cpu
    writer_cpu = time.thread_time() - start_writer
    return _Run(pairs / wall, cpu / pairs * 1e3, writer_cpu / pairs * 1e3, path.stat().st_size)


def _read_run(path: Path, pairs: int) -> tuple[float, float]:
    """(decoded pairs/s, MB/s of encoded frames read without decoding)."""
    start = time.perf_counter()
    with SessionReader(path) as reader:
        n = sum(1 for _ in reader.depth_frames()) + sum(1 for _ in reader.color_frames())
    decoded = time.perf_counter() - start
    start = time.perf_counter()
    with SessionReader(path) as reader:
        size = sum(len(m.data) for _, m in reader.raw_messages())
    raw = time.perf_counter() - start
    if n != 2 * pairs:
        raise AuscultError(f"read back {n} frames, wrote {2 * pairs}: the writer lost frames")
    return pairs / decoded, size / raw / 1e6
