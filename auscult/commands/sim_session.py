"""``auscult sim session`` (a sample session of the virtual rig) and ``auscult bench session``.

Thin: parse the options, apply them to the virtual rig's ``sim.toml`` (``--config``, or the
defaults), hand over to :func:`simulator.sample_session.generate_session`.
"""

from __future__ import annotations

import os
import resource
import shutil
import statistics
import tempfile
from pathlib import Path  # typer evaluates the annotations at run time
from typing import TYPE_CHECKING, Annotated, Final

import typer
from rich.table import Table

from formats.console import console, err_console, progress_bar
from simulator.errors import SimulationError

if TYPE_CHECKING:
    from simulator.sample_session import GeneratedSession

GENERATION_TARGET_S: Final = 30.0
"""Issue 3: a default sample session (5 poses at 300 mm, 1024x768) in at most 30 s."""


def register(sim: typer.Typer, bench: typer.Typer) -> None:
    """Add ``session`` to the ``sim`` group and to the ``bench`` group."""
    sim.command("session")(sim_session)
    bench.command("session")(bench_session)


def _resolution(value: str | None, option: str) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        width, height = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise SimulationError(f"{option} {value!r} must be WIDTHxHEIGHT, e.g. 640x480") from None
    return (width, height)


def _sex(value: str | None) -> str | None:
    if value is None:
        return None
    sexes = {"m": "male", "male": "male", "f": "female", "female": "female"}
    if value.lower() not in sexes:
        raise SimulationError(f"--sex {value!r} must be m or f")
    return sexes[value.lower()]


def _print_result(result: GeneratedSession) -> None:
    t = result.timings_s
    console.print(
        f"wrote [bold]{result.session_path}[/] ({result.size_bytes / 1e6:.1f} MB, "
        f"{result.poses} poses, {result.frames} frame pairs, {result.messages} messages, "
        f"{result.duration_s:.1f} s of recording) and {result.ground_truth_path.name} beside it "
        f"in {t['total']:.1f} s (world {t['world']:.1f} s, renders {t['render']:.1f} s)",
        highlight=False,
    )


def sim_session(  # noqa: PLR0917 - typer options
    out: Annotated[Path, typer.Option(help="Folder to write session.mcap and the ground truth.")],
    config: Annotated[
        Path | None,
        typer.Option(
            help="The virtual rig's sim.toml (default: the built-in virtual rig).", dir_okay=False
        ),
    ] = None,
    body: Annotated[
        str | None,
        typer.Option(help="'generated' (an ANSUR II torso) or a body mesh (PLY with landmarks)."),
    ] = None,
    sex: Annotated[str | None, typer.Option(help="m or f (generated bodies).")] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            help="Seeds the patient (body, placement) and the recording's noise "
            "(default: the config's body seed)."
        ),
    ] = None,
    routine: Annotated[str, typer.Option(help="scan or hand-eye.")] = "scan",
    height_mm: Annotated[float, typer.Option(help="Scan height above the chest.")] = 300.0,
    frames_per_pose: Annotated[int, typer.Option(help="Frame pairs kept per pose.")] = 10,
    poses: Annotated[int, typer.Option(help="Hand-eye routine: calibration poses (10-20).")] = 15,
    depth_res: Annotated[
        str | None, typer.Option(help="Depth mode, 1024x768 | 640x480 | 320x240.")
    ] = None,
    color_res: Annotated[
        str | None, typer.Option(help="Colour mode, 1920x1080 | 1280x720 | 960x540.")
    ] = None,
    breathing: Annotated[
        bool | None, typer.Option("--breathing/--no-breathing", help="Quiet breathing.")
    ] = None,
    hand_eye_error_mm: Annotated[
        float | None, typer.Option(help="True camera's offset from the nominal (default 2 mm).")
    ] = None,
    hand_eye_error_deg: Annotated[
        float | None, typer.Option(help="True camera's rotation from the nominal (0.5 deg).")
    ] = None,
    frames_during_motion: Annotated[
        bool, typer.Option(help="Also keep the 30 fps frames while the robot moves (larger).")
    ] = False,
    joint_speed: Annotated[
        float | None,
        typer.Option(help="Leading-joint speed of the moves, rad/s (default: the rig config's)."),
    ] = None,
    jpeg_quality: Annotated[int, typer.Option(help="Colour JPEG quality.")] = 95,
    compression: Annotated[str, typer.Option(help="Chunk compression: lz4, zstd or none.")] = "lz4",
    subject: Annotated[str, typer.Option(help="Pseudonymous subject id.")] = "S900",
    session_id: Annotated[str | None, typer.Option(help="Session id (default derived).")] = None,
    in_process: Annotated[
        bool, typer.Option(help="Render in this process (no child; small images).")
    ] = False,
) -> None:
    """Write a sample session of the virtual rig: DIR/session.mcap + ground_truth.json.

    The world (body, placement, camera unit, true and nominal hand-eye) is the one
    `auscult sim up` builds from the same sim.toml; the recording is what the recorder writes:
    every stream, the robot at rest at each pose while frames are captured, scan events.

    Example: auscult sim session --body generated --sex f --seed 3 --out sessions/sim-f3
    """
    from simulator.config import SimConfig
    from simulator.sample_session import SessionSpec, configure, generate_session

    sim_config = configure(
        SimConfig.load(config) if config is not None else SimConfig(),
        body=body,
        sex=_sex(sex),
        seed=seed,
        breathing=breathing,
        depth_resolution=_resolution(depth_res, "--depth-res"),
        color_resolution=_resolution(color_res, "--color-res"),
        camera_error_mm=hand_eye_error_mm,
        camera_error_deg=hand_eye_error_deg,
    )
    spec = SessionSpec(
        routine=routine,  # type: ignore[arg-type]  # validated into a Routine
        height_m=height_mm / 1000.0,
        frames_per_pose=frames_per_pose,
        hand_eye_poses=poses,
        frames_during_motion=frames_during_motion,
        joint_speed_rad_s=joint_speed,
        jpeg_quality=jpeg_quality,
        compression=compression,
        subject_id=subject,
        session_id=session_id,
        seed=sim_config.body.seed,
    )
    err_console.print(
        f"building the virtual rig's world ({sim_config.body.source} body, seed "
        f"{sim_config.body.seed})...",
        highlight=False,
    )
    with progress_bar("writing the session") as bar:
        result = generate_session(
            out, sim_config, spec, render_in_child=not in_process, progress=bar
        )
    _print_result(result)


def bench_session(
    runs: Annotated[int, typer.Option(help="Generations to take the median of.")] = 3,
    body: Annotated[str, typer.Option(help="'generated' or a body mesh.")] = "generated",
    depth_res: Annotated[str, typer.Option(help="Depth mode.")] = "1024x768",
    color_res: Annotated[str, typer.Option(help="Colour mode.")] = "1280x720",
    frames_per_pose: Annotated[int, typer.Option(help="Frame pairs per pose.")] = 10,
) -> None:
    """Median time to generate a default sample session (5 poses at 300 mm; target <= 30 s).

    Each run builds the world (body, placement) and writes a whole session into a temporary
    folder, as `auscult sim session` does; the interpreter's start-up and imports are not
    counted (they are paid once per command).
    """
    from simulator.config import SimConfig
    from simulator.sample_session import SessionSpec, configure, generate_session

    config = configure(
        SimConfig(),
        body=body,
        depth_resolution=_resolution(depth_res, "--depth-res"),
        color_resolution=_resolution(color_res, "--color-res"),
    )
    results: list[GeneratedSession] = []
    cpu_self: list[float] = []
    cpu_child: list[float] = []
    loads: list[float] = []
    for run in range(runs):
        folder = Path(tempfile.mkdtemp(prefix="auscult-bench-session-"))
        try:
            before = _cpu_seconds()
            results.append(
                generate_session(
                    folder / "s", config, SessionSpec(frames_per_pose=frames_per_pose, seed=run)
                )
            )
            after = _cpu_seconds()
            cpu_self.append(after[0] - before[0])
            cpu_child.append(after[1] - before[1])
            loads.append(os.getloadavg()[0])
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        err_console.print(f"run {run + 1}/{runs}: {results[-1].timings_s['total']:.1f} s")
    table = Table(title=f"sample session generation, median of {runs} run(s)")
    table.add_column("phase")
    table.add_column("median s", justify="right")
    for phase in ("world", "plan", "write", "render", "ground_truth", "total"):
        table.add_row(phase, f"{statistics.median(r.timings_s[phase] for r in results):.2f}")
    table.add_row("CPU s, this process", f"{statistics.median(cpu_self):.2f}")
    table.add_row("CPU s, render child", f"{statistics.median(cpu_child):.2f}")
    console.print(table)
    total = statistics.median(r.timings_s["total"] for r in results)
    last = results[-1]
    console.print(
        f"median generation {total:.1f} s (target <= {GENERATION_TARGET_S:g} s: "
        f"{'met' if total <= GENERATION_TARGET_S else 'MISSED'}); {last.poses} poses, "
        f"{last.frames} frame pairs, {last.size_bytes / 1e6:.1f} MB. 'render' is the child "
        "process's render time, overlapped with 'write'. Load average after the runs "
        f"{statistics.median(loads):.1f} on {os.cpu_count()} cores: on a busy machine the wall "
        "times stretch, the CPU seconds do not.",
        highlight=False,
    )


def _cpu_seconds() -> tuple[float, float]:
    """CPU seconds (user + system) of this process and of its finished children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime
