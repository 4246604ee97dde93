"""The ``screwgraph demo`` command line: its parser, its checks of the flags and what it prints.

Usage:
    screwgraph demo                               # the top flap of the built-in cabinet; files in results/demo
    screwgraph demo --front front_a               # another front (front_a..front_d)
    screwgraph demo --click 300,310               # the simulated user clicks this pixel (u = column, v = row)
    screwgraph demo --video results/demo/demo.gif # also an animated GIF of the camera

What the demo does and writes is :func:`~screwgraph.demo.demo_run.run_demo`. Progress goes to stderr with
the wall time since the start, the short summary to stdout; a bad flag raises InputError (exit code 2)
before any work. Importing this module stays cheap (no simulator, network or plotting), since the CLI
imports it to build its parser.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from screwgraph.demo.demo_run import DEFAULT_FRONT, DEFAULT_OUT, run_demo
from screwgraph.demo.demo_summary import summary_text
from screwgraph.errors import InputError


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="the full system once: click a handle, vision prior, grasp and open",
                       description="Click, mask, flow network, prior, grasp and open with online estimation, "
                                   "on the built-in scene; writes pictures and a summary.")
    p.add_argument("--front", default=None,
                   help=f"the front to open, whose handle the simulated user clicks (default {DEFAULT_FRONT}, the "
                        "top flap; with --click, the front under the click)")
    p.add_argument("--click", default=None, metavar="U,V",
                   help="click this pixel of the camera image instead (u = column, v = row)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"folder for pictures and summaries (default {DEFAULT_OUT})")
    p.add_argument("--video", default=None, help="also write an animated GIF of the camera here")
    p.add_argument("--seed", type=int, default=0, help="seeds the point subsets given to the network")
    p.add_argument("--time-limit", type=float, default=30.0,
                   help="simulated seconds the opening may take (default 30)")


class _Progress:
    def __init__(self):
        self.start = time.perf_counter()

    def __call__(self, message: str) -> None:
        print(f"[{time.perf_counter() - self.start:5.1f} s] {message}", file=sys.stderr, flush=True)


def run_from_args(args) -> int:
    from screwgraph.trials.open_command import parse_click

    click = parse_click(args.click)
    if not (np.isfinite(args.time_limit) and args.time_limit > 0):
        raise InputError(f"--time-limit must be a positive number of seconds, got {args.time_limit!r}")
    summary, result = run_demo(args.front, click, args.out, args.video, args.seed, args.time_limit, _Progress())
    print(summary_text(summary, result))
    return 0
