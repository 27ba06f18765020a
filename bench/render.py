"""``auscult bench render``: the virtual L515's render, derive and frame-channel costs.

Measured on the phantom body the virtual rig renders (a generated torso on the bed, or any
mesh), from the paper's centre scan pose at 300 mm:

1. one clean 1024x768 depth + 1280x720 colour render (target <= 0.5 s);
2. deriving a delivered frame from it with fresh noise, with and without breathing (must stay
   well under the 33 ms frame period);
3. the frame channel at 30 fps over loopback: pre-derived frames (no render cost) from the frame
   server to (a) the bare channel client and (b) the full driver path (software device, syncer,
   millimetre conversion), with the CPU it costs;
4. a moving camera: how often the background thread re-renders while frames keep flowing.

Wall time and process CPU time are both printed, with the share of the machine other processes
used meanwhile: on a shared 2-core machine wall times stretch when others are busy.
"""

from __future__ import annotations

import resource
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Final

import numpy as np
from rich.table import Table

from formats.console import console
from formats.errors import AuscultError
from formats.geometry import Matrix, interpolate_transform
from rig.l515.channel import FrameChannelClient
from rig.l515.config import L515Config
from rig.l515.driver import L515Camera
from rig.scan_poses import camera_pose
from simulator.bodies.shipped_meshes import MAKEHUMAN_MALE
from simulator.l515.live import LiveL515, LoopedFrames
from simulator.l515.sensors import l515_camera_model
from simulator.l515.server import L515FrameServer
from simulator.l515.simulator import L515Simulator
from simulator.scene import DisplacementField, SceneMesh, StillScene

if TYPE_CHECKING:
    from formats.camera import CameraModel
    from simulator.l515.frames import NoisyFrame

RENDER_TARGET_S: Final = 0.5
FRAME_PERIOD_MS: Final = 1000.0 / 30.0


@dataclass
class _Scene:
    description: str
    mesh: SceneMesh
    breathing: DisplacementField
    T_base_chest: Matrix


class _Meter:
    """Wall time, this process's CPU time and the other processes' share of the machine."""

    def __init__(self) -> None:
        self.wall = time.perf_counter()
        self.cpu = time.process_time()
        self.stat = _cpu_jiffies()

    def stop(self) -> tuple[float, float, float | None]:
        wall = time.perf_counter() - self.wall
        cpu = time.process_time() - self.cpu
        end = _cpu_jiffies()
        others = None
        if self.stat is not None and end is not None:
            busy = (end[0] - self.stat[0]) / 100.0  # USER_HZ
            total = (end[1] - self.stat[1]) / 100.0
            others = max(0.0, busy - cpu) / total if total > 0 else None
        return wall, cpu, others


def _cpu_jiffies() -> tuple[int, int] | None:
    """(busy, total) jiffies of all CPUs from /proc/stat, or None off Linux."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return None
    values = [int(v) for v in fields]
    idle = values[3] + (values[4] if len(values) > 4 else 0)
    return sum(values) - idle, sum(values)


def _load_scene(body: str, seed: int, mesh_path: Path | None) -> _Scene:
    if mesh_path is not None or body == "makehuman":
        import open3d as o3d  # noqa: PLC0415 - only this branch needs it

        path = mesh_path or MAKEHUMAN_MALE
        if not path.is_file():
            raise AuscultError(f"mesh {path} not found; pass --mesh PATH or --body generated")
        m = o3d.io.read_triangle_mesh(path).subdivide_loop(2)
        v = np.asarray(m.vertices, dtype=np.float64)
        tri = np.asarray(m.triangles, dtype=np.int32)
        mesh = SceneMesh(
            vertices=v,
            triangles=tri,
            vertex_colors=np.tile([0.85, 0.66, 0.55], (v.shape[0], 1)),
            reflectivity=np.full(v.shape[0], 0.6),
        )
        chest = np.eye(4)
        chest[:3, 3] = (0.0, 0.35, float(v[(v[:, 1] > 0.3) & (v[:, 1] < 0.45), 2].max()))
        return _Scene(f"{path.name} (Loop-subdivided twice)", mesh, StillScene(), chest)
    from simulator.bodies import make_body, place_body  # noqa: PLC0415 - heavy, built on demand

    placed = place_body(make_body("male", seed=seed), seed=seed)
    return _Scene(
        f"generated male torso on the bed (seed {seed})",
        placed.scene,
        placed.breathing,
        placed.T_base_chest,
    )


def run_render(
    *,
    body: str,
    mesh: Path | None,
    runs: int,
    frames: int,
    channel_s: float,
    seed: int,
) -> None:
    """What ``auscult bench render`` runs (its options and their help: :mod:`bench.cli`)."""
    if runs < 2 or frames < 5 or channel_s < 1.0:
        raise AuscultError(
            f"need --runs >= 2, --frames >= 5, --channel-s >= 1; got {runs}, {frames}, {channel_s}"
        )
    meter = _Meter()
    scene = _load_scene(body, seed, mesh)
    camera = l515_camera_model(seed=seed)
    sim = L515Simulator(scene.mesh, camera, seed=seed)
    build_s = meter.stop()[0]
    T = camera_pose(scene.T_base_chest, offset_x_m=0.0, height_m=0.3)
    console.print(
        f"scene: {scene.description}: {scene.mesh.triangles.shape[0]:,} triangles "
        f"(scene + BVH built in {build_s:.1f} s); camera 300 mm above the chest"
    )
    table = Table(title="virtual L515 (1024x768 depth + 1280x720 colour)")
    for col in ("measurement", "median", "p95 / detail", "CPU", "target"):
        table.add_column(col)

    walls, cpus, others = [], [], []
    clean = sim.render(T)  # warm-up: first-touch allocations
    for _ in range(runs):
        m = _Meter()
        clean = sim.render(T)
        wall, cpu, other = m.stop()
        walls.append(wall)
        cpus.append(cpu)
        if other is not None:
            others.append(other)
    render_wall = statistics.median(walls)
    table.add_row(
        "render pair",
        f"{render_wall * 1000:.0f} ms",
        f"min {min(walls) * 1000:.0f} ms",
        f"{statistics.median(cpus) * 1000:.0f} ms",
        f"<= {RENDER_TARGET_S * 1000:.0f} ms "
        f"({'met' if render_wall <= RENDER_TARGET_S else 'MISSED'})",
    )

    for label, field in (("derive, still", StillScene()), ("derive, breathing", scene.breathing)):
        times, cpu_times = [], []
        for k in range(frames):
            m = _Meter()
            sim.derive(clean, t_s=0.05 * k, breathing=field, frame_number=k + 1)
            wall, cpu, _ = m.stop()
            times.append(wall * 1000)
            cpu_times.append(cpu * 1000)
        med = statistics.median(times)
        table.add_row(
            label,
            f"{med:.1f} ms",
            f"p95 {np.percentile(times, 95):.1f} ms",
            f"{statistics.median(cpu_times):.1f} ms",
            f"<< {FRAME_PERIOD_MS:.1f} ms ({'met' if med < FRAME_PERIOD_MS / 2 else 'MISSED'})",
        )

    looped = [
        sim.derive(clean, t_s=0.1 * k, breathing=scene.breathing, frame_number=k + 1)
        for k in range(4)
    ]
    for label, row in (
        ("channel only", _channel_only(camera, looped, channel_s)),
        ("channel + driver", _channel_driver(camera, looped, channel_s)),
    ):
        table.add_row(label, *row, "30 fps, 0 lost")

    table.add_row("moving camera", *_moving(sim, scene, channel_s), "renders back to back")
    console.print(table)
    if others:
        console.print(
            f"other processes used {statistics.median(others) * 100:.0f} % of the machine "
            "(median over the render runs); wall times stretch accordingly"
        )
    console.print(
        "channel rows: pre-derived frames (no render cost), server and client in this process; "
        "CPU in cores for both ends together"
    )


def _channel_only(
    camera: CameraModel, frames: list[NoisyFrame], seconds: float
) -> tuple[str, str, str]:
    numbers: list[int] = []
    with L515FrameServer(LoopedFrames(camera, frames)) as server:
        client = FrameChannelClient(str(server.endpoint))
        client.connect()
        client.start(lambda frame, _ns: numbers.append(frame.frame_number))
        time.sleep(0.5)
        start_n = len(numbers)
        m = _Meter()
        time.sleep(seconds)
        wall, cpu, _ = m.stop()
        got = numbers[start_n:]
        client.close()
    lost = (got[-1] - got[0] + 1 - len(got)) if got else 0
    return (f"{len(got) / wall:.1f} fps", f"{lost} lost", f"{cpu / wall:.2f} cores")


def _channel_driver(
    camera: CameraModel, frames: list[NoisyFrame], seconds: float
) -> tuple[str, str, str]:
    with L515FrameServer(LoopedFrames(camera, frames)) as server:
        config = L515Config(backend="virtual", endpoint=str(server.endpoint))
        with L515Camera(config) as cam:
            for _ in range(10):
                cam.read()
            before = cam.stats()
            m = _Meter()
            n = 0
            deadline = time.perf_counter() + seconds
            while time.perf_counter() < deadline:
                cam.read()
                n += 1
            wall, cpu, _ = m.stop()
            after = cam.stats()
    lost = after.depth_gaps - before.depth_gaps
    return (f"{n / wall:.1f} fps", f"{lost} lost", f"{cpu / wall:.2f} cores")


def _moving(sim: L515Simulator, scene: _Scene, seconds: float) -> tuple[str, str, str]:
    start = camera_pose(scene.T_base_chest, offset_x_m=-0.1, height_m=0.3)
    end = camera_pose(scene.T_base_chest, offset_x_m=0.1, height_m=0.3)
    clock = {"t0": time.perf_counter() + 1e9}  # the motion starts once the renderer is up

    def pose() -> Matrix:
        f = min(max((time.perf_counter() - clock["t0"]) / seconds, 0.0), 1.0)
        return interpolate_transform(start, end, f)

    children_before = _children_cpu()
    live = LiveL515(sim, pose, breathing=scene.breathing)
    live.start()
    delivered: list[float] = []
    renders_before = live.renders
    clock["t0"] = time.perf_counter()
    m = _Meter()
    try:
        period = 1.0 / 30.0
        next_t = time.perf_counter()
        while time.perf_counter() - clock["t0"] < seconds:
            frame = live.next_frame()
            delivered.append(frame.origin.render_age_s)
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        wall, cpu, _ = m.stop()
    finally:
        live.stop()
    # The render child's CPU is known once it has been reaped (it includes its start-up).
    child = _children_cpu() - children_before
    renders = live.renders - renders_before
    ages = np.asarray(delivered)
    return (
        f"{renders / wall:.1f} renders/s",
        f"{len(ages) / wall:.1f} fps delivered; render age p95 {np.percentile(ages, 95):.2f} s",
        f"{cpu / wall:.2f} cores + render process {child:.1f} s CPU",
    )


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime
