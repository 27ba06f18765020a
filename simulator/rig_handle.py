"""``--rig rig.toml`` or ``--rig sim``: the rig a command runs on, real or virtual.

``record``, ``replay`` and ``demo`` take ``--rig``. A path is a real rig's config. ``sim``
starts ``auscult sim up`` in a child process for the duration of the command and yields the
rig config pointing at it (:meth:`rig.config.RigConfig.for_virtual_rig`); the drivers then run
exactly as on hardware. Usage::

    with open_rig(rig_option, sim_config=sim_toml) as rig:
        rig.config          # RigConfig for the drivers
        rig.virtual         # VirtualRigProcess (side channel, ground truth) or None
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rig.config import RigConfig
from simulator.rig_process import VirtualRigProcess

if TYPE_CHECKING:
    from collections.abc import Iterator

SIM: str = "sim"
"""The ``--rig`` value that means "start a virtual rig"."""


@dataclass(frozen=True, kw_only=True)
class RigHandle:
    """The rig a command runs on."""

    config: RigConfig
    virtual: VirtualRigProcess | None
    """The running virtual rig (``--rig sim``), else ``None``."""


@contextmanager
def virtual_rig(
    *,
    sim_config: Path | None = None,
    template: RigConfig | None = None,
    host: str | None = None,
    workdir: Path | None = None,
    timeout_s: float = 180.0,
) -> Iterator[RigHandle]:
    """Start a virtual rig, yield its rig config, stop it (as Ctrl-C does) afterwards.

    Parameters
    ----------
    sim_config : Path, optional
        The virtual rig's ``sim.toml``.
    template : RigConfig, optional
        A rig config to keep everything but the endpoints of (see ``for_virtual_rig``).
    host : str, optional
        Loopback address (default: a free one derived from this process id).
    workdir : Path, optional
        Where the ready file and the simulator's log go.
    timeout_s : float
        Longest start-up.

    """
    with VirtualRigProcess.start(
        config=sim_config, host=host, workdir=workdir, timeout_s=timeout_s
    ) as process:
        config = RigConfig.for_virtual_rig(process.ready, template)
        yield RigHandle(config=config, virtual=process)


@contextmanager
def open_rig(rig: str | Path, *, sim_config: Path | None = None) -> Iterator[RigHandle]:
    """The rig of a ``--rig`` option: ``sim`` (a virtual rig for the run) or a ``rig.toml``."""
    if str(rig) == SIM:
        with virtual_rig(sim_config=sim_config) as handle:
            yield handle
        return
    yield RigHandle(config=RigConfig.load(Path(rig)), virtual=None)


def write_virtual_ground_truth(process: VirtualRigProcess, session_dir: Path) -> Path:
    """Write the virtual rig's ground truth beside a session it recorded (``ground_truth.json``).

    The truth as the patient lies now, with the true ``T_tool0_camera`` (the session carries the
    nominal one), so ``auscult evaluate`` can score processing on a ``--rig sim`` recording just
    as on a generated sample session. The true surface file is not written (the side channel
    serves no meshes); the evaluation then skips the cloud-to-surface distances.
    """
    from simulator.ground_truth import ground_truth_from_dict, write_ground_truth  # noqa: PLC0415

    doc = process.side.ground_truth()
    gt = ground_truth_from_dict(doc, origin=f"the virtual rig at {process.host}")
    return write_ground_truth(gt, session_dir)
