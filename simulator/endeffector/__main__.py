"""Run the end-effector devices on their own against a fixed surface (no robot, no world).

``python -m simulator.endeffector [--host 127.0.0.1] [--gap-mm -5] [--ready-file PATH]``

The surface sits ``--gap-mm`` beyond the stethoscope's resting tip (negative: pressed in), with
an optional breathing motion; the devices (servo pty, Net F/T, DAQ, stethoscope) serve on the
given loopback address, and their endpoints are printed as JSON and written to the ready file.
This is what ``auscult bench endeffector`` measures, and a bench for the spring-force loop.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import threading
from pathlib import Path

from rig.pacing import RateLoop
from simulator.daq.config import DaqSimConfig
from simulator.endeffector.config import EndEffectorConfig
from simulator.endeffector.rig import EndEffectorRig
from simulator.mightyzap.config import MightyZapSimConfig
from simulator.netft.config import NetFTSimConfig
from simulator.stethoscope.config import StethoscopeSimConfig
from simulator.stethoscope.listening import Listening

TICK_HZ = 500.0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m simulator.endeffector", description=__doc__)
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to serve on")
    parser.add_argument("--netft-rate", type=float, default=1000.0, help="RDT rate, Hz")
    parser.add_argument("--gap-mm", type=float, default=-5.0, help="surface beyond the tip, mm")
    parser.add_argument("--breathing-mm", type=float, default=0.0, help="surface motion, mm")
    parser.add_argument("--breathing-hz", type=float, default=0.25)
    parser.add_argument("--site-mm", type=float, default=0.0, help="to a heart-sound source")
    parser.add_argument("--servo-link", type=Path, default=None, help="symlink to the pty")
    parser.add_argument("--ready-file", type=Path, default=None, help="write endpoints here")
    return parser


def main() -> None:
    """Serve until SIGINT/SIGTERM."""
    args = _parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    # Several I/O threads share the GIL: hand it over every 1 ms rather than every 5 ms, so a
    # serial reply or an RDT record is not held up behind the tick or another server's work.
    sys.setswitchinterval(0.001)
    host = args.host
    rig = EndEffectorRig(
        physics=EndEffectorConfig(),
        servo=MightyZapSimConfig(initial_position_raw=2048),
        netft=NetFTSimConfig(host=host, rate_hz=args.netft_rate),
        daq=DaqSimConfig(host=host),
        stethoscope=StethoscopeSimConfig(host=host),
        servo_link=args.servo_link,
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with rig:
        endpoints = rig.endpoints()
        text = json.dumps(endpoints, indent=2)
        if args.ready_file is not None:
            partial = args.ready_file.with_suffix(".partial")
            partial.write_text(text)
            partial.replace(args.ready_file)
        print(text, flush=True)
        loop = RateLoop(TICK_HZ, name="sim-endeffector")
        t = 0.0
        listening = Listening.at(args.site_mm / 1000.0)
        try:
            while not stop.is_set():
                loop.sleep()
                t += 1.0 / TICK_HZ
                gap = args.gap_mm + args.breathing_mm * math.sin(
                    2 * math.pi * args.breathing_hz * t
                )
                rig.tick(1.0 / TICK_HZ, gap / 1000.0, listening=listening)
        except KeyboardInterrupt:
            pass
    stats = loop.stats()
    print(f"tick {stats.rate_hz:.1f} Hz, p99 jitter {stats.jitter_p99_s * 1e3:.2f} ms", flush=True)


if __name__ == "__main__":
    main()
