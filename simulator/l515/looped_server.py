"""An L515 frame server that loops pre-rendered frames: the camera path without the renderer.

``auscult bench record`` and the recorder's throughput tests measure *the recorder*; the live
virtual camera's renderer would share the two cores with it and turn a slow render into
recorder drops. This child process renders the phantom once (one view from the scan routine's
middle pose, derived :data:`LOOPED_FRAMES` times with fresh noise and breathing) and serves it
looped at the camera's frame rate through the same frame channel as the live camera, so the
recorder reads it through the pyrealsense2 software device, syncer and driver as on the rig.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from typing import TYPE_CHECKING, Any, Final, Self

from formats.errors import AuscultError

if TYPE_CHECKING:
    from multiprocessing.connection import Connection
    from types import TracebackType

LOOPED_FRAMES: Final = 8
START_TIMEOUT_S: Final = 300.0
"""Building the scenario and one render take seconds; minutes on a starved machine."""


def _serve(conn: Connection, serial: str, fps: int) -> None:
    """Child process: pre-render the phantom, serve it looped at ``fps`` until the pipe closes."""
    from rig.scan_poses import camera_pose  # noqa: PLC0415 - child-only imports
    from simulator.config import SimConfig  # noqa: PLC0415
    from simulator.l515.live import LoopedFrames  # noqa: PLC0415
    from simulator.l515.server import L515FrameServer, virtual_device_info  # noqa: PLC0415
    from simulator.sample_session.scenario import build_scenario  # noqa: PLC0415

    try:
        world = build_scenario(SimConfig())
        simulator = world.camera_simulator()
        T = camera_pose(world.patient.placed.T_base_chest, offset_x_m=0.0, height_m=0.30)
        clean = simulator.render(T, render_id=1)
        breathing = world.patient.placed.breathing
        frames = [
            simulator.derive(clean, t_s=0.4 * k, breathing=breathing, frame_number=k + 1)
            for k in range(LOOPED_FRAMES)
        ]
        server = L515FrameServer(
            LoopedFrames(simulator.camera, frames),
            endpoint="tcp://127.0.0.1:0",
            fps=fps,
            device=virtual_device_info(serial),
        )
        server.start()
        endpoint = str(server.endpoint)
    except (AuscultError, OSError) as err:
        conn.send({"ok": False, "error": str(err)})
        return
    conn.send({"ok": True, "endpoint": endpoint, "pid": os.getpid()})
    try:
        while not conn.poll(0.5):
            pass
    except (EOFError, OSError):
        pass
    finally:
        server.stop()


class LoopedFrameServer:
    """The looped-frames server child; ``endpoint`` goes into ``rig.camera.endpoint``.

    Pass the virtual rig's camera serial so the recorder sees the device it expects.
    """

    def __init__(self, serial: str, fps: int) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(target=_serve, args=(child, serial, fps), daemon=True)
        self._process.start()
        child.close()
        if not self._conn.poll(START_TIMEOUT_S):
            self.close()
            raise AuscultError(
                f"the looped L515 frame server did not start within {START_TIMEOUT_S:g} s"
            )
        reply: dict[str, Any] = self._conn.recv()
        if not reply.get("ok"):
            self.close()
            raise AuscultError(f"the looped L515 frame server failed: {reply.get('error')}")
        self.endpoint = str(reply["endpoint"])
        self.pid = int(reply["pid"])

    def close(self) -> None:
        """Stop the child (it stops serving when the pipe closes)."""
        self._conn.close()
        self._process.join(timeout=10.0)
        if self._process.is_alive():
            self._process.terminate()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
