"""``auscult bench rig`` against one ``auscult sim up``: the end-effector and camera sections.

``auscult bench rig`` (:mod:`bench.rig_sections`) measures RTDE; this module adds, against the same
virtual rig:

- ``endeffector``: the F/T stream at 1 kHz (records/s, loss) and the MightyZap read round trip,
  measured by ``bench.endeffector.measure_section`` (the same code ``auscult bench endeffector``
  runs), here against the full virtual rig rather than the end-effector alone;
- ``world``: the world's own 500 Hz tick (rate, cycles skipped, period p99, cost of its body),
  from the side channel's counters;
- ``camera``: frames per second the virtual L515 delivers over its frame channel, counter gaps,
  and the CPU share of the camera's processes (the frame server and its render process) and of
  the whole simulator.

While every section runs, a background client stays connected to the camera's frame channel, so
the simulator derives and sends 30 fps of 1024x768 depth + 1280x720 colour throughout, as it
does for a recording: the RTDE and F/T figures are taken with the camera being served.
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from bench.endeffector import ProcessCpu, measure_section, section_rows
from bench.rig_sections import BenchSection, RigTarget, Row
from formats.console import console
from formats.errors import AuscultError
from rig.errors import DeviceError
from rig.l515.channel import FrameChannelClient
from rig.ready_file import ReadyFile

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from rig.l515.wire import FrameMessage

TARGET_CAMERA_FPS: Final = 29.0
"""30 fps delivered, allowing one frame in thirty late on a loaded machine."""


def _endpoint(target: RigTarget, name: str) -> dict[str, Any]:
    ends = target.endpoints.get(name)
    if not isinstance(ends, dict):
        raise AuscultError(
            f"the {name} figures need a virtual rig's endpoints: run auscult bench rig without "
            "--ur-host (it starts auscult sim up), or give --ready-file of a running one"
        )
    return ends


_ENDEFFECTOR_KEYS: Final = (
    "netft_records_per_s",
    "netft_loss_fraction",
    "netft_interarrival_p99_s",
    "servo_round_trip_median_s",
    "servo_round_trip_p99_s",
    "simulator_cpu_share",
)


def measure_endeffector(target: RigTarget, duration_s: float) -> dict[str, float]:
    """F/T rate and loss, servo round trip (``bench.endeffector.measure_section``).

    A device that fails during a run (on an overloaded machine the servo's 0.1 s reply timeout
    can pass) is reported, and the run's figures are NaN (printed as "nan", judged a miss),
    rather than ending the benchmark.
    """
    ends = {"netft": _endpoint(target, "netft"), "servo": _endpoint(target, "servo")}
    try:
        return measure_section(ends, duration_s, simulator_pid=target.simulator_pid)
    except DeviceError as err:
        console.print(f"[red]endeffector run failed:[/] {err}", highlight=False)
        return dict.fromkeys(_ENDEFFECTOR_KEYS, math.nan)


def endeffector_rows(m: dict[str, float]) -> list[Row]:
    """The end-effector section's rows; its CPU row is the simulator's main process here."""
    rows = []
    for name, value, target, ok in section_rows(m):
        label = "virtual rig main process CPU" if name == "end-effector simulator CPU" else name
        rows.append(Row(name=label, value=value, target=target, ok=ok))
    return rows


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (Linux ``/proc``)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError, IndexError, ValueError):
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


class _CpuOf:
    """CPU share of several processes together."""

    def __init__(self, pids: list[int]) -> None:
        self._meters = []
        for pid in pids:
            with contextlib.suppress(AuscultError):
                self._meters.append(ProcessCpu(pid))

    def share(self) -> float:
        if not self._meters:
            return math.nan
        return sum(m.share() for m in self._meters)


def _count_frames(endpoint: str, frames: Any, gaps: Any, stop: Any) -> None:
    """Child process: receive frames from the channel and count them until ``stop`` is set."""
    client = FrameChannelClient(endpoint, connect_timeout_s=10.0)
    last = [-1]

    def on_frame(frame: FrameMessage, _received_ns: int) -> None:
        if last[0] >= 0 and frame.frame_number > last[0] + 1:
            with gaps.get_lock():
                gaps.value += frame.frame_number - last[0] - 1
        last[0] = frame.frame_number
        with frames.get_lock():
            frames.value += 1

    client.connect()
    client.start(on_frame)
    try:
        stop.wait()
    finally:
        client.close()


class _FrameCounter:
    """A frame-channel client that only counts, in a process of its own.

    Receiving 30 fps of 4.3 MB frames keeps a thread busy; in the benchmark's process it would
    compete for the GIL with the very clients (RTDE, F/T, servo) being measured.
    """

    def __init__(self, endpoint: str) -> None:
        ctx = mp.get_context("spawn")
        self._frames = ctx.Value("q", 0)
        self._gaps = ctx.Value("q", 0)
        self._stop = ctx.Event()
        self._process = ctx.Process(
            target=_count_frames,
            args=(endpoint, self._frames, self._gaps, self._stop),
            name="bench-camera-client",
            daemon=True,
        )

    def start(self, timeout_s: float = 60.0) -> None:
        """Start receiving; return once the first frame has arrived."""
        self._process.start()
        deadline = time.monotonic() + timeout_s
        while self.counts()[0] == 0:
            if not self._process.is_alive() or time.monotonic() > deadline:
                self.close()
                raise AuscultError(
                    f"no frame from the virtual L515 within {timeout_s:g} s; is it serving?"
                )
            time.sleep(0.05)

    def counts(self) -> tuple[int, int]:
        """Frames received and frame-counter gaps so far."""
        return int(self._frames.value), int(self._gaps.value)

    def close(self) -> None:
        """Stop receiving."""
        self._stop.set()
        self._process.join(5.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(2.0)


_LOAD_KEY: Final = "camera_load"
"""``RigTarget.endpoints`` key of the background frame counter (:func:`run_on_virtual_rig`)."""


def measure_camera(target: RigTarget, duration_s: float) -> dict[str, float]:
    """Frames delivered over the channel, counter gaps, camera and simulator CPU.

    Counts on the background client when there is one (a second client would double the
    sending), else on a client of its own.
    """
    camera = _endpoint(target, "camera")
    pids = target.endpoints.get("pids", {})
    camera_pid = int(pids.get("camera", 0))
    camera_pids = [camera_pid, *_children(camera_pid)] if camera_pid else []
    main = [target.simulator_pid] if target.simulator_pid else []
    load = target.endpoints.get(_LOAD_KEY)
    counter = load if isinstance(load, _FrameCounter) else _FrameCounter(str(camera["endpoint"]))
    if counter is not load:
        counter.start()
        time.sleep(1.0)  # past the connection's first frames
    try:
        frames0, gaps0 = counter.counts()
        camera_cpu, total_cpu = _CpuOf(camera_pids), _CpuOf(main + camera_pids)
        t0 = time.monotonic()
        time.sleep(duration_s)
        elapsed = time.monotonic() - t0
        frames1, gaps1 = counter.counts()
        shares = camera_cpu.share(), total_cpu.share()
    finally:
        if counter is not load:
            counter.close()
    return {
        "camera_fps": (frames1 - frames0) / elapsed,
        "camera_frame_gaps": float(gaps1 - gaps0),
        "camera_cpu_share": shares[0],
        "simulator_total_cpu_share": shares[1],
    }


def camera_rows(m: dict[str, float]) -> list[Row]:
    """The camera section's rows."""
    cores = os.cpu_count() or 1
    rows = [
        Row(
            name="camera frames/s (1024x768 depth + 1280x720 colour)",
            value=f"{m['camera_fps']:.1f}",
            target=f">= {TARGET_CAMERA_FPS:g}",
            ok=m["camera_fps"] >= TARGET_CAMERA_FPS,
        ),
        Row(name="camera frame-counter gaps", value=f"{m['camera_frame_gaps']:.0f}"),
    ]
    for key, name in (
        ("camera_cpu_share", "camera processes CPU (frame server + renderer)"),
        ("simulator_total_cpu_share", "virtual rig CPU, all processes"),
    ):
        share = m[key]
        if not math.isnan(share):
            rows.append(
                Row(
                    name=name,
                    value=f"{100 * share:.0f} % of a core ({100 * share / cores:.0f} % of {cores})",
                )
            )
    return rows


def measure_world(target: RigTarget, duration_s: float) -> dict[str, float]:
    """The world's own tick over ``duration_s``, from the side channel's counters."""
    from simulator.sidechannel import SideChannelClient  # noqa: PLC0415 - simulator only here

    ends = _endpoint(target, "side_channel")
    with SideChannelClient(str(ends["host"]), int(ends["port"])) as side:
        before = side.state()["tick"]
        t0 = time.monotonic()
        time.sleep(duration_s)
        after = side.state()["tick"]
        elapsed = time.monotonic() - t0
    ran = after["ticks"] - before["ticks"]
    missed = after["missed_cycles"] - before["missed_cycles"]
    return {
        "world_ticks_per_s": ran / elapsed,
        "world_missed_fraction": missed / max(1, ran + missed),
        "world_period_p99_s": float(after["period_p99_s"]),
        "world_tick_cost_p99_s": float(after["cost_p99_s"]),
    }


def world_rows(m: dict[str, float]) -> list[Row]:
    """The world section's rows (the tick that drives the UR controller and everything else)."""
    return [
        Row(
            name="world tick rate",
            value=f"{m['world_ticks_per_s']:.1f} Hz",
            target=">= 495 Hz",
            ok=m["world_ticks_per_s"] >= 495.0,
        ),
        Row(
            name="world cycles skipped (woke late)",
            value=f"{100 * m['world_missed_fraction']:.2f} %",
        ),
        Row(name="world tick period p99", value=f"{1e3 * m['world_period_p99_s']:.2f} ms"),
        Row(name="world tick body p99", value=f"{1e3 * m['world_tick_cost_p99_s']:.3f} ms"),
    ]


DEVICE_SECTIONS: Final = [
    BenchSection(name="world", measure=measure_world, rows=world_rows),
    BenchSection(name="endeffector", measure=measure_endeffector, rows=endeffector_rows),
    BenchSection(name="camera", measure=measure_camera, rows=camera_rows),
]
"""Sections that need a virtual rig's endpoints (``RigTarget.endpoints``: the ready file)."""


def _target(ready: ReadyFile, load: _FrameCounter) -> RigTarget:
    from simulator.sidechannel import SideChannelClient  # noqa: PLC0415 - simulator only here

    side = SideChannelClient(ready.side_channel.host, ready.side_channel.port)

    def state() -> dict[str, Any]:
        tick = side.call("state")["state"]["tick"]
        return {"ticks": tick["ticks"], "missed_cycles": tick["missed_cycles"]}

    return RigTarget(
        ur_host=ready.ur.host,
        simulator_pid=ready.pids.get("main"),
        endpoints={**ready.to_dict(), _LOAD_KEY: load},
        simulator_state=state,
    )


@contextlib.contextmanager
def _camera_load(ready: ReadyFile) -> Iterator[_FrameCounter]:
    counter = _FrameCounter(ready.camera.endpoint)
    counter.start()
    try:
        yield counter
    finally:
        counter.close()


def run_on_virtual_rig(
    run: Callable[[RigTarget], None], *, rt_priority: int, ready_file: Path | None = None
) -> None:
    """Call ``run(target)`` against a running ``sim up`` (``ready_file``) or one started here.

    The started one ticks with SCHED_FIFO ``rt_priority`` when permitted, as a controller does.
    A background client keeps the camera streaming throughout (the camera section counts its
    frames).
    """
    if ready_file is not None:
        ready = ReadyFile.load(ready_file)
        console.print(f"virtual rig on {ready.host} (pids {ready.pids})")
        with _camera_load(ready) as load:
            run(_target(ready, load))
        return
    from simulator.rig_process import VirtualRigProcess  # noqa: PLC0415 - only when simulating

    workdir = Path(tempfile.mkdtemp(prefix="auscult-bench-rig-"))
    config = workdir / "sim.toml"
    config.write_text(f"rt_priority = {json.dumps(rt_priority)}\n")
    with VirtualRigProcess.start(config=config, workdir=workdir) as sim:
        console.print(
            f"auscult sim up: simulated UR controller on {sim.host}, F/T, servo, DAQ, "
            f"stethoscope and L515 beside it (pids {sim.ready.pids}); log {sim.log_file}"
        )
        with _camera_load(sim.ready) as load:
            time.sleep(1.0)  # past the camera connection's first frames
            run(_target(sim.ready, load))
