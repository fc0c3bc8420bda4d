"""A long hover, paced ×1, beside CPU hogs: how far the vehicle strays, how far simulation time falls behind.

The default vehicle takes off to 10 m and holds for --minutes of wall time while --hogs processes (busy loops at
normal priority) want a core each, as QGroundControl, a browser and an IDE do on a laptop. Figures: the largest
distance from the hover point (truth), the factor achieved against the ×1 asked, link losses, resent frames, and
whether the plant said it fell behind.
"""

from __future__ import annotations

import argparse
import math
import time

from tools.bench_stack import _cpu_hogs, _progress


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", type=float, default=10.0, help="wall minutes of hover (default 10)")
    p.add_argument("--hogs", type=int, default=2, help="CPU hogs beside the vehicle (default 2)")


def run(args: argparse.Namespace) -> dict:
    from quadsitl.errors import UserError
    from tools.simulation import Simulation

    if not args.minutes > 0 or args.hogs < 0:
        raise UserError(f"--minutes {args.minutes:g} --hogs {args.hogs}: expected minutes > 0 and hogs >= 0")
    with Simulation(lockstep=False, speed=1.0, seed=7, script="arm; takeoff 10; hold 100000", quiet=False) as sim:
        sim.wait_statustext("script: hold 100000", timeout=120)
        sim.sleep(3.0)
        hover, sim_start = sim.position, sim.sim_time
        worst = 0.0
        with _cpu_hogs(args.hogs):
            wall_start = time.monotonic()
            end, report = wall_start + args.minutes * 60, wall_start + 30
            while time.monotonic() < end:
                sim.pump(0.05)
                p = sim.position
                worst = max(worst, math.dist((p.n, p.e, p.d), (hover.n, hover.e, hover.d)))
                if time.monotonic() >= report:
                    report += 30
                    _progress(f"soak: {time.monotonic() - wall_start:.0f} s of {args.minutes * 60:.0f}, "
                              f"worst {worst:.3f} m from the hover point")
            wall = time.monotonic() - wall_start
            simulated = sim.sim_time - sim_start
        said = "falls behind the wall clock" in sim.output_text()
        failsafes = sim.failsafes
    stats = sim.plant_stats
    return {
        "wall_s": wall,
        "sim_s": simulated,
        "achieved_factor": simulated / wall,
        "hogs": args.hogs,
        "max_distance_from_hover_m": worst,
        "link_losses": stats.get("link_losses"),
        "resent_frames": stats.get("resent_frames"),
        "said_it_fell_behind": said,
        "failsafes": failsafes,
        "final_tilt_deg": stats.get("final_tilt_deg"),
    }
