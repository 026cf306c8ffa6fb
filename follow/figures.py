"""The figures of README.md, regenerated from the current code: ``make figures``.

Every table in the README that holds measured or computed figures sits between the markers
``<!-- figures:NAME -->`` and ``<!-- /figures:NAME -->``; this script replaces the text
between them with a fresh table and a line saying which commit made it, with which command
and on how loaded a machine. ``python -m follow.figures --list`` names the tables,
``--only NAME`` regenerates some of them. The raw JSON of every run goes to
``out/figures/NAME.json``.

It lives under follow/ because most tables come from running ``follow sim`` (one subprocess
per cell, as a user would run it); the computed ones call experiments/ directly.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from shared.child_python import child_env, module_command

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ("straight", "turn", "circle", "figure8", "zigzag", "stop-go")
TARGET_SCENARIOS = ("straight", "turn", "circle", "figure8")
#: issue 19's six and issue 14's two (the person steps back; the person sidesteps out of view)
WORLD_SCENARIOS = SCENARIOS + ("approach", "escape")
CONTROLLERS = ("p2p", "direction", "hybrid", "fov")
SIM_DURATION_S = 20.0


def _fmt(value, spec: str, none: str = "-") -> str:
    return none if value is None else format(value, spec)


def follow_json(args: list[str], timeout_s: float = 900.0) -> dict:
    """The JSON summary of one ``follow ARGS --json`` run, or ``{"failed": reason}``."""
    env = child_env({**os.environ, "FOLLOW_PROGRESS": "0"})
    try:
        proc = subprocess.run(module_command("follow", *args, "--json"), capture_output=True, text=True,
                              timeout=timeout_s, env=env, cwd=REPO)
    except subprocess.TimeoutExpired:
        return {"failed": f"timed out after {timeout_s:.0f} s"}
    lines = proc.stdout.strip().splitlines()
    try:
        return json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError):
        tail = proc.stderr.strip().splitlines()[-1:] or [""]
        return {"failed": f"exit {proc.returncode}: {tail[0][:200]}"}


def sim_cell(s: dict) -> str:
    """followed or lost; longest loss; following error; range estimation error; fps; latency p95."""
    if "failed" in s:
        return f"run failed ({s['failed']})"
    state = "**lost**" if s["lost"] else "followed"
    return (f"{state}; gap {_fmt(s['longest_loss_s'], '.1f')} s; follow {_fmt(s.get('following_error_rms_m'), '.2f')} m; "
            f"est {_fmt(s.get('range_error_rms_m'), '.3f')} m; {_fmt(s.get('perception_fps'), '.0f')} fps; "
            f"p95 {_fmt(s['latency_ms'].get('p95'), '.0f')} ms")


def seed_cell(s: dict) -> str:
    """followed or lost; range estimation error; fps; latency p50 / p95."""
    if "failed" in s:
        return f"run failed ({s['failed']})"
    state = "**lost**" if s["lost"] else "followed"
    lat = s["latency_ms"]
    return (f"{state}; est {_fmt(s.get('range_error_rms_m'), '.3f')} m; {_fmt(s.get('perception_fps'), '.1f')} fps; "
            f"{_fmt(lat.get('p50'), '.0f')} / {_fmt(lat.get('p95'), '.0f')} ms")


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _sim_args(scenario: str, controller: str, speed: float, seed: int, world: str = "ideal",
              duration_s: float = SIM_DURATION_S) -> list[str]:
    # The controller and seed tables compare in the ideal world; the world tables say theirs.
    return ["sim", "--scenario", scenario, "--controller", controller, "--speed", f"{speed:g}",
            "--duration", f"{duration_s:g}", "--seed", str(seed), "--world", world]


def _sim_grid(rows: list[tuple[str, str, int]], columns: list[str], speed: float, cell, bar,
              world: str = "ideal", controller: str = "hybrid", duration_s: float = SIM_DURATION_S) -> tuple[list[list[str]], list]:
    """Run ``follow sim`` for every (row, column): ``rows`` are (label, scenario or "", seed),
    ``columns`` scenarios or controllers (whichever the rows do not fix; ``controller`` when
    the columns are scenarios)."""
    runs, table = [], []
    for label, scenario, seed in rows:
        line = [label]
        for column in columns:
            run = {"scenario": scenario or column, "controller": column if scenario else controller, "seed": seed}
            s = follow_json(_sim_args(run["scenario"], run["controller"], speed, seed, world, duration_s))
            runs.append({**run, "summary": s})
            line.append(cell(s))
            bar.update(1)
        table.append(line)
    return table, runs


def sim_controllers(speed: float, bar) -> tuple[str, list, str]:
    rows, runs = _sim_grid([(s, s, 0) for s in SCENARIOS], list(CONTROLLERS), speed, sim_cell, bar)
    command = f"follow sim --scenario S --controller C --speed {speed:g} --duration {SIM_DURATION_S:g} --seed 0"
    return markdown_table([f"scenario ({speed:g} m/s)", *CONTROLLERS], rows), runs, command


def sim_seeds(speed: float, bar) -> tuple[str, list, str]:
    rows, runs = _sim_grid([(f"seed {n}", "", n) for n in (0, 1, 2)], list(TARGET_SCENARIOS), speed, seed_cell, bar)
    command = f"follow sim --scenario S --controller hybrid --speed {speed:g} --duration {SIM_DURATION_S:g} --seed N"
    return markdown_table([f"hybrid, {speed:g} m/s", *TARGET_SCENARIOS], rows), runs, command


def world_cell(s: dict) -> str:
    """Issue 19's targets: lost beyond the longest occlusion + 1 s, wrong-target time, range
    error, slowest re-acquisition, fps, latency p95; issue 14's: following error (0.15 m at
    1 m/s, 0.25 m faster), nearest person (0.8 m), a search found within 3 s; a target missed
    is in bold."""
    if "failed" in s:
        return f"run failed ({s['failed']})"
    speed = s.get("speed_m_s") or 1.0
    follow_target = 0.15 if speed <= 1.0 else 0.25
    follow = s.get("following_error_rms_m")
    nearest = s.get("min_distance_m")
    found = [x.get("found_after_s") for x in s.get("searches") or []]
    occlusions = s.get("occlusions") or []
    longest_occlusion = max((o["duration_s"] for o in occlusions), default=0.0)
    # An occlusion not re-acquired counts as never only when the run watched for the 1 s the
    # target allows; one still going on at the end, or ending within its last second, is unjudged.
    judged = [o for o in occlusions if o.get("reacquired_after_s") is not None or (o.get("observed_after_s") or 0.0) >= 1.0]
    reacquired = [o.get("reacquired_after_s") for o in judged]
    slowest = None if not reacquired else (float("inf") if None in reacquired else max(reacquired))
    bold = lambda text, missed: f"**{text}**" if missed else text  # noqa: E731
    gap = s["longest_loss_s"]
    rng = s.get("range_error_rms_m")
    lat = s["latency_ms"].get("p95")
    parts = [bold(f"gap {gap:.1f} s / occl {longest_occlusion:.1f} s", gap > longest_occlusion + 1.0),
             bold(f"wrong {_fmt(s.get('wrong_target_s'), '.1f')} s", (s.get("wrong_target_s") or 0.0) > 0.0),
             bold(f"est {_fmt(rng, '.3f')} m", rng is None or rng > 0.10),
             bold("reacq never" if slowest == float("inf") else f"reacq {_fmt(slowest, '.1f')} s", slowest is not None and slowest > 1.0),
             bold(f"{_fmt(s.get('perception_fps'), '.0f')} fps", (s.get("perception_fps") or 0.0) < 15.0),
             bold(f"p95 {_fmt(lat, '.0f')} ms", lat is None or lat > 100.0),
             bold(f"follow {_fmt(follow, '.2f')} m", follow is None or follow > follow_target)
             + f" ({_fmt(s.get('following_error_unobstructed_rms_m'), '.2f')} m unobstructed)",
             bold(f"nearest {_fmt(nearest, '.2f')} m", nearest is None or nearest < 0.8)]
    if found:
        parts.append(bold("search: never found" if None in found else f"found in {max(found):.1f} s",
                          None in found or max(found) > 3.0))
    return "; ".join(parts)


def sim_worlds(world: str, speed: float, scenarios, seeds, bar) -> tuple[str, list, str]:
    """The issues' own runs: the default controller, the default 30 s walk."""
    from follow.simulation.run import SimOptions

    default = SimOptions()
    rows, runs = _sim_grid([(f"seed {n}", "", n) for n in seeds], list(scenarios), speed, world_cell, bar, world,
                           default.controller, default.duration_s)
    command = f"follow sim --world {world} --scenario S --speed {speed:g} --seed N (controller {default.controller}, {default.duration_s:g} s)"
    return markdown_table([f"{world}, {speed:g} m/s", *scenarios], rows), runs, command


def pose_sim_table(bar) -> tuple[str, list, str]:
    from experiments import pose_sim

    names = [("roll", "rotation_deg"), ("pitch", "rotation_deg"), ("yaw", "rotation_deg"),
             ("tx", "translation_m"), ("ty", "translation_m"), ("tz", "translation_m")]
    results = {method: pose_sim.simulate(10000, 0, method) for method in ("thesis", "best")}
    bar.update(1)
    thesis = results["thesis"]["thesis"]
    rows = [["thesis tables 4.2/4.3", *(f"{thesis[g][n]['mean_abs']:.4f} / {thesis[g][n]['std']:.4f}" for n, g in names)]]
    for method, r in results.items():
        rows.append([f"ours, `{method}` ({r['used']} of {r['trials']} trials used)",
                     *(f"{r[g][n]['mean_abs']:.4f} / {r[g][n]['std']:.4f}" for n, g in names)])
    header = ["", "roll deg", "pitch deg", "yaw deg", "tx m", "ty m", "tz m"]
    return markdown_table(header, rows), results, "follow experiment pose-sim --trials 10000 --seed 0 --method M"


def _poles(points) -> str:
    """Closed-loop poles, a complex pair once as re +- im i."""
    return ", ".join(f"{re_:.4f} +- {im:.4f}i" if im > 1e-9 else f"{re_:.4f}" for re_, im in points if im >= -1e-9)


def _loop_text(loop: dict) -> str:
    complex_pair = any(abs(im) > 1e-9 for _, im in loop.get("closed_loop_poles", []))
    parts = [f"poles {_poles(loop['closed_loop_poles'])}"] if "closed_loop_poles" in loop else []
    if complex_pair and "damping" in loop:
        parts.append(f"damping {loop['damping']:.3f}")
    if "phase_margin_deg" in loop:
        parts.append(f"PM {loop['phase_margin_deg']:.2f} deg")
    if "bandwidth_rad_s" in loop:
        parts.append(f"BW {loop['bandwidth_rad_s']:.3f} rad/s")
    return "; ".join(parts)


#: What the thesis's printed figures need to be read right (docs/control-design.md derives them).
THESIS_NOTES = {"rotation_p2p": "poles printed as 0.0908: 0.908 reproduces the rest",
                "orientation_inner": "reproduced only if dt is applied twice"}


def controller_design_table(bar) -> tuple[str, dict, str]:
    from experiments import controller_design as cd

    report = cd.design_report()
    bar.update(1)
    labels = {"forward": "forward (PI, parallel form of fig. 3.24)"}
    rows = []
    for name, loop in report["loops"].items():
        thesis = _loop_text(loop.get("thesis") or {})
        if name in THESIS_NOTES:
            thesis += f" ({THESIS_NOTES[name]})"
        rows.append([labels.get(name, name), _loop_text(loop), thesis])
    return markdown_table(["loop", "computed", "thesis"], rows), report, "follow experiment controller-design"


def pot_tracking_table(bar) -> tuple[str, dict, str]:
    from experiments import planar_tracking

    report = planar_tracking.run(REPO.parent / "shared" / "data" / "pot-V25_2", ("sift", "klt"))
    bar.update(1)
    return planar_tracking.markdown(report), report, "follow bench track --dataset ../shared/data/pot-V25_2 --markdown"


def pot_stress_table(bar) -> tuple[str, dict, str]:
    from experiments import stress

    report = stress.run(REPO.parent / "shared" / "data" / "pot-V25_2")
    bar.update(1)
    return stress.markdown(report), report, "follow bench stress --dataset ../shared/data/pot-V25_2 --markdown"


def match_pairs_table(bar) -> tuple[str, dict, str]:
    from experiments import match_pairs

    data = REPO.parent / "shared" / "data"
    report = match_pairs.run(data / "graf", data / "pot-V25_2" / "frames" / "00000001.jpg")
    bar.update(1)
    return match_pairs.markdown(report), report, "python -m follow.figures --only match-pairs (experiments/match_pairs.py)"


def pose_clip_table(bar) -> tuple[str, dict, str]:
    from experiments import pose_clip

    report = pose_clip.run(40)
    bar.update(1)
    return pose_clip.markdown(report), report, "python -m follow.figures --only pose-clip (experiments/pose_clip.py, 40 rendered frames)"


@dataclass(frozen=True)
class Figure:
    name: str
    runs: int  # progress steps
    make: Callable


FIGURES = {f.name: f for f in [
    Figure("sim-controllers-1.0", len(SCENARIOS) * len(CONTROLLERS), lambda bar: sim_controllers(1.0, bar)),
    Figure("sim-controllers-1.5", len(SCENARIOS) * len(CONTROLLERS), lambda bar: sim_controllers(1.5, bar)),
    Figure("sim-seeds-1.0", 3 * len(TARGET_SCENARIOS), lambda bar: sim_seeds(1.0, bar)),
    Figure("sim-seeds-1.5", 3 * len(TARGET_SCENARIOS), lambda bar: sim_seeds(1.5, bar)),
    Figure("world-realistic-1.0", 3 * len(WORLD_SCENARIOS), lambda bar: sim_worlds("realistic", 1.0, WORLD_SCENARIOS, (0, 1, 2), bar)),
    Figure("world-realistic-1.5", 3 * len(TARGET_SCENARIOS),
           lambda bar: sim_worlds("realistic", 1.5, TARGET_SCENARIOS, (0, 1, 2), bar)),
    Figure("world-ideal-1.0", len(SCENARIOS), lambda bar: sim_worlds("ideal", 1.0, SCENARIOS, (0,), bar)),
    Figure("pose-sim", 1, pose_sim_table),
    Figure("pot-tracking", 1, pot_tracking_table),
    Figure("pot-stress", 1, pot_stress_table),
    Figure("pose-clip", 1, pose_clip_table),
    Figure("match-pairs", 1, match_pairs_table),
    Figure("controller-design", 1, controller_design_table),
]}


def provenance(command: str) -> str:
    """Which commit made a table, when, with what command, on how loaded a machine."""
    def git(*args: str) -> str:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True)
        return out.stdout.strip() if out.returncode == 0 else ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    if git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!README.md"):
        commit += " plus uncommitted changes"
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    day = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return (f"_Made by `make figures` at commit {commit}, {day}, {os.cpu_count()} CPUs, load average {load} "
            f"at the end; each cell from `{command}`._")


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the block between ``name``'s markers replaced by ``body``; ValueError when
    the markers are missing."""
    pattern = re.compile(rf"(<!-- figures:{re.escape(name)} -->\n).*?(\n<!-- /figures:{re.escape(name)} -->)", re.S)
    if not pattern.search(text):
        raise ValueError(f"README has no <!-- figures:{name} --> ... <!-- /figures:{name} --> block")
    return pattern.sub(lambda m: m.group(1) + body + m.group(2), text, count=1)


def main(argv: list[str] | None = None) -> int:
    from follow.commands.common import progress

    parser = argparse.ArgumentParser(prog="python -m follow.figures", description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append", choices=sorted(FIGURES), metavar="NAME",
                        help="regenerate only this table (repeatable)")
    parser.add_argument("--list", action="store_true", help="name the tables and exit")
    parser.add_argument("--readme", type=Path, default=REPO / "README.md")
    parser.add_argument("--out", type=Path, default=REPO / "out" / "figures", help="raw JSON of every run")
    args = parser.parse_args(argv)
    if args.list:
        for name, figure in FIGURES.items():
            print(f"{name}  ({figure.runs} run{'s' if figure.runs != 1 else ''})")
        return 0
    wanted = [FIGURES[n] for n in (args.only or FIGURES)]
    text = args.readme.read_text()
    for figure in wanted:  # refuse before spending an hour on runs
        try:
            replace_block(text, figure.name, "")
        except ValueError as error:
            print(f"follow.figures: error: {error}", file=sys.stderr)
            return 2
    args.out.mkdir(parents=True, exist_ok=True)
    with progress(total=sum(f.runs for f in wanted), desc="figures") as bar:
        for figure in wanted:
            table, raw, command = figure.make(bar)
            (args.out / f"{figure.name}.json").write_text(json.dumps(raw, indent=1, default=str))
            text = replace_block(args.readme.read_text(), figure.name, f"{table}\n\n{provenance(command)}")
            args.readme.write_text(text)
            print(f"{figure.name}: written to {args.readme.name}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
