"""The commands that read results: analytics, export, eval, eval-pose and render-frame."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sportcap.commands import refuse_overwriting


def _analytics(args) -> int:
    from sportcap.analytics import run
    from sportcap.analytics.pipeline import OUTPUTS

    refuse_overwriting([Path(args.result) / n for n in OUTPUTS], args.roster, args.config)
    s = run(args.result, args.config, roster=args.roster)
    for w in s["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    teams = ", ".join(f"{n} {t}" for t, n in s["teams"].items())
    print(f"analysed {s['players']} tracks ({teams}) over {s['frames']} frames ({s['duration_s']:.1f} s) in {s['seconds']:.1f} s; "
          f"{s['speed_spikes']} speed and {s['accel_spikes']} acceleration spikes capped; {len(s['warnings'])} warnings; "
          f"wrote {', '.join(s['outputs'])} in {args.result}")
    return 0


def _export(args) -> int:
    from sportcap.formats import lineup, metrica_epts, tracab

    if args.format == "rerun":
        from sportcap.export.rerun_teams import write_team_recording

        s = write_team_recording(args.result, args.out, progress=not args.quiet, venue=args.venue)
        print(f"wrote {s['path']} ({s['frames']} frames, {s['players']} players, teams {', '.join(s['teams']) or 'none'}) "
              f"with the recording id of {s['session']}: open both, `rerun {s['session']} {s['path']}`")
        return 0
    session = lineup.read_session(args.result, venue=args.venue)
    paths = {"tracab": tracab, "metrica-epts": metrica_epts}[args.format].write(session, args.out, progress=not args.quiet)
    for w in session.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if session.dropped:
        print(f"warning: {session.dropped} rows left out: a second track of the same player in a frame", file=sys.stderr)
    teams = ", ".join(f"{t} {len(session.team(t))}" for t in lineup.TEAMS if session.team(t))
    print(f"exported {len(session.frames)} frames at {session.frame_rate} Hz, {len(session.players)} players ({teams}"
          f"{'; no players.csv: one team, track ids as jerseys' if session.single_team else ''}) as {args.format}; "
          f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def eval_tracks(args) -> int:
    from sportcap.evaluate.cli import main_eval

    return main_eval(args.rest)


def eval_pose(args) -> int:
    from sportcap.evaluate.pose import main_eval_pose

    return main_eval_pose(args.rest)


def _render_frame(args) -> int:
    from sportcap.sim.render import render_frame

    refuse_overwriting([args.out], *Path(args.session).glob("*"))
    out = render_frame(Path(args.session), args.frame, Path(args.out))
    print(f"wrote {out}")
    return 0


def add_parsers(sub) -> None:
    """analytics, export, eval, eval-pose, render-frame."""
    an = sub.add_parser("analytics", help="physical, body and team metrics of a result folder: players.csv, team.csv, report.html")
    an.add_argument("result", type=Path, help="result folder of `sportcap process` (tracks.csv, and bodies.npz if captured)")
    an.add_argument("--config", default=None, help="analytics YAML or a name in configs/analytics (default: default)")
    an.add_argument("--roster", default=None, help="roster YAML naming tracks: players: [{track, at, team, jersey, name}]")
    an.set_defaults(func=_analytics)

    ex = sub.add_parser("export", help="a result folder as TRACAB or Metrica EPTS tracking data (kloppy reads both), or its rerun team layer")
    ex.add_argument("result", type=Path, help="result folder of `sportcap process` (tracks.csv; players.csv of `sportcap analytics` for teams)")
    ex.add_argument("--format", required=True, choices=("tracab", "metrica-epts", "rerun"),
                    help="tracab: tracab_raw.dat + tracab_metadata.json; metrica-epts: epts_raw.txt + epts_metadata.xml; "
                         "rerun: analytics.rrd (teams, shapes, labels) to open with session.rrd")
    ex.add_argument("--out", required=True, type=Path, help="output folder")
    ex.add_argument("--venue", default=None, help="venue for the pitch size (default: the result's summary.json, else football)")
    ex.add_argument("--quiet", action="store_true", help="no progress bar")
    ex.set_defaults(func=_export)

    ev = sub.add_parser("eval", help="score tracks against ground truth (MOTA, IDF1, HOTA); `sportcap eval --help`", add_help=False)
    ev.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    ev.set_defaults(func=eval_tracks)

    ep = sub.add_parser("eval-pose", help="score captured bodies against ground truth (J/V Err, Ang Err by distance and occlusion); `sportcap eval-pose --help`", add_help=False)
    ep.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    ep.set_defaults(func=eval_pose)

    rf = sub.add_parser("render-frame", help="draw one frame of a simulated session (bird's-eye and side view) to PNG")
    rf.add_argument("session", help="folder written by `sportcap simulate`")
    rf.add_argument("--frame", type=int, default=0, help="frame index (default 0)")
    rf.add_argument("--out", required=True, help="PNG file")
    rf.set_defaults(func=_render_frame)
