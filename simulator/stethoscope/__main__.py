"""Run the virtual stethoscope on its own: ``python -m simulator.stethoscope [--force 5]``.

The diaphragm sits at a fixed force and distance from a heart-sound source under a reference
chest wall (``--force``, ``--distance-mm``; ``Listening.at``), so a client hears heart sounds at
the SNR those imply.
"""

from __future__ import annotations

import argparse
import logging
import time

from simulator.stethoscope.config import StethoscopeSimConfig
from simulator.stethoscope.listening import Listening
from simulator.stethoscope.model import StethoscopeModel
from simulator.stethoscope.server import StethoscopeServer


def main() -> None:
    """Parse options, serve until Ctrl-C."""
    parser = argparse.ArgumentParser(prog="python -m simulator.stethoscope", description=__doc__)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=49170)
    parser.add_argument("--force", type=float, default=5.0, help="contact force, N")
    parser.add_argument("--distance-mm", type=float, default=0.0, help="to the source")
    parser.add_argument("--bpm", type=float, default=72.0, help="heart rate")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    config = StethoscopeSimConfig(host=args.host, port=args.port, heart_rate_bpm=args.bpm)
    model = StethoscopeModel(config)
    model.set_contact(args.force, Listening.at(args.distance_mm / 1000.0))
    with StethoscopeServer(model) as server:
        print(
            f"virtual stethoscope: {server.endpoints()}, expected SNR "
            f"{model.expected_snr_db():.1f} dB (Ctrl-C to stop)",
            flush=True,
        )
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    main()
