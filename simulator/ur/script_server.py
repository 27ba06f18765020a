"""The script port (30003): receives URScript programs, saves them, starts them.

``RTDEControlInterface`` connects here in its constructor (even with script upload off) and
writes ``def rtde_control(): ... end`` when it wants the program (re)started. A program is
complete at the ``end`` line that closes its ``def``; a client may send several programs over
one connection, or one per connection. Lines that are not part of a ``def`` (single-line
script commands a client may send) are logged and ignored: only the ur_rtde control script is
emulated.
"""

from __future__ import annotations

import logging
import re
import time
from typing import TYPE_CHECKING

from simulator.ur.tcp import TcpListener

if TYPE_CHECKING:
    import socket
    from pathlib import Path

    from simulator.ur.model import RobotModel

_log = logging.getLogger(__name__)
_DEF = re.compile(r"^def\s+\w+\s*\(")
_END = re.compile(r"^end\s*$")


def split_programs(text: str) -> tuple[list[str], str]:
    """Complete programs (``def`` at column 0 up to its column-0 ``end``) and the remainder."""
    programs: list[str] = []
    lines = text.splitlines(keepends=True)
    rest_tail = ""
    if lines and not lines[-1].endswith("\n") and not _END.match(lines[-1]):
        rest_tail = lines.pop()
    current: list[str] = []
    for line in lines:
        if not current:
            if _DEF.match(line):
                current.append(line)
            elif line.strip():
                _log.info("script port: ignoring a line outside any program: %r", line[:80])
            continue
        current.append(line)
        if _END.match(line):
            programs.append("".join(current))
            current = []
    return programs, "".join(current) + rest_tail


class ScriptServer:
    """Receives programs on ``(host, port)`` and hands them to the model."""

    def __init__(
        self, model: RobotModel, host: str, port: int, *, save_dir: Path | None = None
    ) -> None:
        self.model = model
        self.save_dir = save_dir
        if save_dir is not None:
            save_dir.mkdir(parents=True, exist_ok=True)
        self.saved: list[Path] = []
        self._listener = TcpListener("script", host, port, self._serve)
        self.address = self._listener.address
        model.add_connection_dropper(self._listener.drop)

    def _serve(self, sock: socket.socket, client_id: int) -> None:
        del client_id
        pending = ""
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                return
            pending += chunk.decode("utf-8", "replace")
            programs, pending = split_programs(pending)
            for program in programs:
                self._save(program)
                self.model.receive_script(program)

    def _save(self, program: str) -> None:
        if self.save_dir is None:
            return
        path = (
            self.save_dir / f"script_{time.strftime('%Y%m%d-%H%M%S')}_{len(self.saved):03d}.script"
        )
        path.write_text(program, encoding="utf-8")
        self.saved.append(path)
        _log.info("script port: saved %d bytes to %s", len(program), path)

    def close(self) -> None:
        """Stop serving."""
        self._listener.stop()
