"""Eclipse SUMO on the same roundabout and the same capacity experiment as ``roundabout capacity``:
the east entry at saturation, the west and south arms sending Q veh/h each to the north exit,
the east entry's flow into the ring and the circulating flow in front of it counted after a
warm-up; printed beside the HCM 6th edition's single-lane model.

Needs the optional ``bench`` extra (``pip install eclipse-sumo libsumo sumolib``; about 800 MB, so
not in CI's extras). Run:

    python benchmarks/sumo_capacity.py --conflicting 0,100,200,300,400,500,600 --minutes 10

The network is built from the RoundaboutConfig's sizes with netconvert: four ring nodes on the
ring's centre circle (radius island_radius + ring_width / 2) joined counter-clockwise by one-lane
ring edges drawn along the arc, one entry and one exit edge per arm out to the arm's end
(outer_radius + arm_length), lanes of lane_width (the ring ring_width), every edge at v_max;
netconvert's roundabout detection gives the ring the right of way. Cars: SUMO's default
car-following model (Krauss) and junction model, 5 m long (the c-zone), at most v_max = 5 m/s,
accelerating at 2.5 m/s², braking at 2.5 (decel) and 5 m/s² (emergency), as our actions allow.
Arrivals: ``vehsPerHour`` flows (fixed headways); SUMO inserts a car when its lane has room (an
insertion backlog is SUMO's queue off the road). Step 0.25 s, as ours.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from roundabout_env import RoundaboutConfig  # noqa: E402

ARC_POINTS = 12  # shape points of a quarter of the ring


def write_network(config: RoundaboutConfig, folder: Path) -> Path:
    """net.xml of the roundabout (module docstring), built with SUMO's netconvert."""
    from sumolib import checkBinary

    ring = config.island_radius + config.ring_width / 2.0
    end = config.outer_radius + config.arm_length
    nodes, edges = ["<nodes>"], ["<edges>"]
    for arm in range(4):
        angle = arm * math.pi / 2.0
        nodes.append(f'<node id="r{arm}" x="{ring * math.cos(angle):.3f}" y="{ring * math.sin(angle):.3f}"/>')
        nodes.append(f'<node id="e{arm}" x="{end * math.cos(angle):.3f}" y="{end * math.sin(angle):.3f}"/>')
        lane = f'numLanes="1" speed="{config.v_max}" width="{config.lane_width}"'
        edges.append(f'<edge id="in{arm}" from="e{arm}" to="r{arm}" {lane} priority="1"/>')
        edges.append(f'<edge id="out{arm}" from="r{arm}" to="e{arm}" {lane} priority="1"/>')
        arc = [angle + (math.pi / 2.0) * k / ARC_POINTS for k in range(ARC_POINTS + 1)]
        shape = " ".join(f"{ring * math.cos(a):.3f},{ring * math.sin(a):.3f}" for a in arc)
        edges.append(
            f'<edge id="ring{arm}" from="r{arm}" to="r{(arm + 1) % 4}" numLanes="1" speed="{config.v_max}" '
            f'width="{config.ring_width}" priority="2" shape="{shape}"/>'
        )
    (folder / "nodes.nod.xml").write_text("\n".join([*nodes, "</nodes>"]))
    (folder / "edges.edg.xml").write_text("\n".join([*edges, "</edges>"]))
    net = folder / "net.xml"
    subprocess.run(
        [
            checkBinary("netconvert"),
            "--node-files",
            str(folder / "nodes.nod.xml"),
            "--edge-files",
            str(folder / "edges.edg.xml"),
            "--roundabouts.guess",
            "true",
            "--no-turnarounds",
            "true",
            "--output-file",
            str(net),
        ],
        check=True,
        capture_output=True,
    )
    return net


def write_routes(
    folder: Path, demand: float, conflicting: float, seconds: float, config: RoundaboutConfig
) -> Path:
    """routes.rou.xml: the east arm at ``demand``, west and south at ``conflicting`` [veh/h], all to north."""
    lines = [
        "<routes>",
        f'<vType id="car" length="{config.czone_length}" maxSpeed="{config.v_max}" accel="2.5" decel="2.5" '
        'emergencyDecel="5" sigma="0.5"/>',
    ]
    for arm, flow in ((0, demand), (2, conflicting), (3, conflicting)):
        if flow > 0:
            lines.append(
                f'<flow id="f{arm}" type="car" from="in{arm}" to="out1" begin="0" end="{seconds}" '
                f'vehsPerHour="{flow}" departSpeed="max" departLane="best"/>'
            )
    lines.append("</routes>")
    path = folder / "routes.rou.xml"
    path.write_text("\n".join(lines))
    return path


def capacity_point(net: Path, routes: Path, seconds: float, warmup: float, dt: float) -> dict:
    """Entry flow of the east arm into the ring, circulating flow past its entry [veh/h], steps/s."""
    import libsumo

    libsumo.start(
        [
            "sumo",
            "-n",
            str(net),
            "-r",
            str(routes),
            "--step-length",
            str(dt),
            "--no-step-log",
            "true",
            "--seed",
            "0",
        ]
    )
    seen: set[str] = set()
    entered = passed = steps = 0
    started = time.perf_counter()
    while libsumo.simulation.getTime() < seconds:
        libsumo.simulationStep()
        steps += 1
        counting = libsumo.simulation.getTime() > warmup
        for vehicle in libsumo.edge.getLastStepVehicleIDs("ring0"):
            if vehicle in seen:
                continue
            seen.add(vehicle)
            if counting:
                if vehicle.startswith("f0."):
                    entered += 1
                else:
                    passed += 1
    wall = time.perf_counter() - started
    libsumo.close()
    hours = (seconds - warmup) / 3600.0
    circulating = passed / hours
    return {
        "circulating_veh_h": circulating,
        "entry_veh_h": entered / hours,
        "hcm_veh_h": 1380.0 * math.exp(-1.02e-3 * circulating),
        "steps_per_s": steps / wall,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--conflicting", default="0,100,200,300,400,500,600")
    parser.add_argument("--demand", type=float, default=1800.0)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--warmup", type=float, default=60.0)
    parser.add_argument(
        "--ours",
        nargs="*",
        default=[],
        metavar="LABEL=FILE",
        help="capacity.jsonl files of `roundabout capacity` runs to draw beside SUMO's points",
    )
    parser.add_argument("--plot", default=None, help="a PNG of SUMO's points, the --ours runs and the HCM")
    args = parser.parse_args(argv)
    try:
        import libsumo  # noqa: F401
        import sumo
        import sumolib  # noqa: F401
    except ImportError:
        print("needs the bench extra: pip install eclipse-sumo libsumo sumolib", file=sys.stderr)
        return 2
    os.environ.setdefault("SUMO_HOME", sumo.SUMO_HOME)  # where sumolib finds netconvert
    config = RoundaboutConfig()
    seconds = args.minutes * 60.0
    print(
        "| conflicting demand [veh/h/arm] | SUMO v_c [veh/h] | SUMO entry capacity [veh/h] "
        "| HCM c(v_c) [pc/h] | SUMO steps/s |"
    )
    print("|---:|---:|---:|---:|---:|")
    points = []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        net = write_network(config, folder)
        for q in [float(item) for item in args.conflicting.split(",")]:
            routes = write_routes(folder, args.demand, q, seconds, config)
            point = capacity_point(net, routes, seconds, args.warmup, config.dt)
            points.append(point)
            print(
                f"| {q:g} | {point['circulating_veh_h']:.0f} | {point['entry_veh_h']:.0f} | "
                f"{point['hcm_veh_h']:.0f} | {point['steps_per_s']:.0f} |",
                flush=True,
            )
    if args.plot:
        from agents.media.plots import plot_capacity

        series = {}
        for item in args.ours:
            label, _, file = item.rpartition("=")
            series[label or file] = [json.loads(line) for line in Path(file).read_text().splitlines()]
        series["Eclipse SUMO (Krauss, its junction model, v ≤ 5 m/s)"] = points
        print(f"wrote {plot_capacity(series, args.plot)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
