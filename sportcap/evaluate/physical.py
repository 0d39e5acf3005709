"""`sportcap eval --physical`: a result's physical, body and team metrics against the simulator's
ground truth, as FIFA's quality programme for tracking systems scores them.

Matching: the prediction's frames are paired with the ground truth's by time (tracks_io.align)
and its tracks with the players by pose.match_tracks (Hungarian on the mean ground distance, then
fragments joined to the player whose frames they extend). Each player's matched tracks, on the
frames each is scored for and is within the gate of him (a track following another player after
an identity switch is the tracker's identity error, which `sportcap eval` scores), are stitched
into one predicted track; the player's ground truth (its pelvis, and its joints) on the same
frames is the reference, so a frame left out counts on neither side (the coverage says how
many). Both go through the same analytics (sportcap.analytics: the configured filter, caps,
bands and thresholds), so the errors are the measurement's, not the definition's.

Scores: position RMSE and bias (prediction - truth, ground plane), speed RMSE overall and by the
true speed's band, per player the error of total distance, of each band's distance, of top
speed, sprint counts equal or not, step-count error (with bodies), and the team of each matched
player-frame (the predicted home / away taken for the truth's teams 0 / 1 the way that agrees
most, officials "other").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from sportcap.analytics.body import body_metrics
from sportcap.analytics.config import AnalyticsConfig, KinematicsConfig
from sportcap.analytics.kinematics import Motion, TrackTable, kinematics
from sportcap.analytics.physical import physical_metrics
from sportcap.analytics.pipeline import body_stamps, compute, iter_joints, read_tracks
from sportcap.analytics.teams import AWAY, HOME, OTHER
from sportcap.atomic import atomic_path, read_npz
from sportcap.errors import InputError, SportcapError
from sportcap.evaluate.pose import match_tracks
from sportcap.evaluate.tracks_io import align, read

GT_OTHER = 2  # the simulator's team of officials


@dataclass
class Stitched:
    """A result's tracks stitched into one predicted track per ground-truth player, on the
    aligned frames (module docstring).

    players (P,) rows of the ground truth's players, number (P,) their player numbers; t (T,)
    seconds of the aligned ground-truth frames, g_idx / p_idx (T,) their frame indices in the
    ground truth and the prediction (-1: none); track_ids (K,); match {track row: player
    position}; on (P, T) the frames a player is scored on, owner (P, T) the track row scoring it
    (-1: none); pred_xy, pred_v, gt_xy (P, T, 2) metres and m/s (NaN off the scored frames);
    truth_frames: the ground truth's player-frames in the aligned span.
    """

    players: np.ndarray
    number: np.ndarray
    t: np.ndarray
    g_idx: np.ndarray
    p_idx: np.ndarray
    track_ids: np.ndarray
    match: dict
    on: np.ndarray
    owner: np.ndarray
    pred_xy: np.ndarray
    pred_v: np.ndarray
    gt_xy: np.ndarray
    truth_frames: int

    def motion(self, xy: np.ndarray, cfg: KinematicsConfig, v: np.ndarray | None = None) -> Motion:
        """The (P, T, 2) positions on the scored frames (and velocities) through the analytics'
        kinematics, one track per player (ids: players). Without velocities (the truth) the
        tracker filter falls back to central differences."""
        if v is None and cfg.filter == "tracker":
            cfg = dataclasses.replace(cfg, filter="raw")
        pp, tt = np.nonzero(self.on)
        return kinematics(
            TrackTable.from_rows(self.players[pp], self.t[tt], xy[pp, tt], None if v is None else v[pp, tt]), cfg
        )


def stitch(gt_path: str | Path, result_dir: str | Path, gate_m: float = 1.0) -> Stitched:
    """Align and match a result's tracks.csv against gt.npz and stitch them per player."""
    result_dir = Path(result_dir)
    gt_ts, pred_ts = read(gt_path), read(result_dir / "tracks.csv")
    g_idx, p_idx = align(gt_ts, pred_ts)
    if not len(g_idx):
        raise InputError(f"{result_dir}: no frame of the prediction falls on the ground truth {gt_path} in time")
    df, _ = read_tracks(result_dir / "tracks.csv")
    col = {f: j for j, f in enumerate(p_idx.tolist()) if f >= 0}
    frame = np.searchsorted(pred_ts.timestamps_ns, df["timestamp_ns"].to_numpy())
    keep = np.array([f in col for f in frame.tolist()], bool)
    track_ids, k = np.unique(df["track_id"].to_numpy()[keep], return_inverse=True)
    j = np.array([col[f] for f in frame[keep].tolist()], np.int64)
    T = len(g_idx)
    pred = np.full((len(track_ids), T, 4), np.nan)
    pred[k, j] = df[["x", "y", "vx", "vy"]].to_numpy()[keep]
    present = [np.asarray(gt_ts.frame_ids[f]) for f in g_idx]
    players = np.unique(np.concatenate(present)) if present else np.zeros(0, np.int64)
    truth = np.full((len(players), T, 3), np.nan)
    for jj, f in enumerate(g_idx):
        truth[np.searchsorted(players, gt_ts.frame_ids[f]), jj] = gt_ts.positions[f]
    pelvis = np.concatenate([pred[..., :2], np.zeros((len(track_ids), T, 1))], -1)
    match, scored = match_tracks(pelvis, np.concatenate([truth[..., :2], np.zeros((len(players), T, 1))], -1), gate_m)
    owner = np.full((len(players), T), -1)
    for kk, p in match.items():
        owner[p, scored[kk]] = kk
    # a frame where the player's track is off him (following another player after an identity
    # switch) scores the tracker's identity, which MOTA / IDF1 do, not the measurement: left out
    rows, cols = np.nonzero(owner >= 0)
    off = np.linalg.norm(pred[owner[rows, cols], cols, :2] - truth[rows, cols, :2], axis=1) > gate_m
    owner[rows[off], cols[off]] = -1
    on = owner >= 0
    rows, cols = np.nonzero(on)
    pr = np.full((len(players), T, 4), np.nan)
    pr[rows, cols] = pred[owner[rows, cols], cols]
    gt = read_npz(gt_path, InputError, "ground-truth file")
    number = np.asarray(gt.get("player_ids", np.arange(1, int(players.max(initial=-1)) + 2)))[players]
    return Stitched(
        players,
        number,
        gt_ts.timestamps_ns[g_idx] * 1e-9,
        g_idx,
        p_idx,
        track_ids,
        match,
        on,
        owner,
        pr[..., :2],
        pr[..., 2:],
        np.where(on[..., None], truth[..., :2], np.nan),
        int(np.isfinite(truth[..., 0]).sum()),
    )


def sample_speed(motion: Motion, players: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(P, T) each player's speed at its grid sample nearest each time (NaN where it has none
    within half a step)."""
    out = np.full((len(players), len(t)), np.nan)
    row = {int(i): r for r, i in enumerate(motion.ids)}
    for p, pid in enumerate(players.tolist()):
        if pid not in row:
            continue
        s = slice(motion.start[row[pid]], motion.start[row[pid] + 1])
        ts = motion.t[s]
        i = np.clip(np.searchsorted(ts, t), 0, len(ts) - 1)
        i = np.where((i > 0) & (np.abs(ts[np.maximum(i - 1, 0)] - t) < np.abs(ts[i] - t)), i - 1, i)
        out[p] = np.where(np.abs(ts[i] - t) <= motion.dt / 2 + 1e-6, motion.speed[s][i], np.nan)
    return out


def evaluate_physical(
    gt_path: str | Path, result_dir: str | Path, config: AnalyticsConfig | str | None = None, gate_m: float = 1.0
) -> dict:
    """Scores of a result folder against gt.npz (module docstring): {"summary", "players"}."""
    cfg = config if isinstance(config, AnalyticsConfig) else AnalyticsConfig.load(config)
    result_dir = Path(result_dir)
    a = compute(result_dir, cfg)
    st = stitch(gt_path, result_dir, gate_m)
    on = st.on
    m_pred = st.motion(st.pred_xy, cfg.kinematics, st.pred_v)
    m_gt = st.motion(st.gt_xy, cfg.kinematics)
    phys_pred, phys_gt = physical_metrics(m_pred, cfg.physical), physical_metrics(m_gt, cfg.physical)
    sel = np.searchsorted(st.players, m_pred.ids)  # positions of the players with frames
    sp_pred, sp_gt = sample_speed(m_pred, st.players, st.t), sample_speed(m_gt, st.players, st.t)
    d = (st.pred_xy - st.gt_xy)[on]
    both = on & np.isfinite(sp_pred) & np.isfinite(sp_gt)
    err = (sp_pred - sp_gt)[both]
    edges = np.asarray(cfg.physical.speed_bands_kmh) / 3.6
    band_of = np.searchsorted(edges, sp_gt[both], side="right") - 1
    by_band = []
    for b in range(len(edges)):
        e = err[band_of == b]
        hi = f"{cfg.physical.speed_bands_kmh[b + 1]:g}" if b + 1 < len(edges) else ""
        by_band.append(
            {
                "band": f"band{b + 1} {cfg.physical.speed_bands_kmh[b]:g}-{hi} km/h",
                "frames": len(e),
                "speed_rmse_mps": _rms(e),
                "speed_bias_mps": float(e.mean()) if len(e) else None,
            }
        )
    table = pd.DataFrame(
        {
            "player": st.number[sel],
            "tracks": [" ".join(str(int(st.track_ids[k])) for k in sorted(st.match) if st.match[k] == p) for p in sel],
            "frames": on[sel].sum(1),
        }
    )
    for col in (
        "time_on_s",
        "distance_m",
        *[c for c in phys_gt if c.startswith("band")],
        "top_speed_mps",
        "sprints",
        "accelerations",
        "decelerations",
        "metabolic_power_wkg",
    ):
        table[f"{col}_gt"] = phys_gt[col]
        table[f"{col}_pred"] = phys_pred[col]
    team = _team_scores(a, st, gt_path)
    bodies = _body_scores(result_dir, gt_path, st, m_pred, m_gt, cfg, table, sel)
    d_all = np.linalg.norm(d, axis=1)
    summary = _summary(table, d, d_all, err, team, bodies, st)
    summary["speed_by_band"] = by_band
    return {"summary": summary, "players": table}


def _rms(e: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(np.square(e)))) if len(e) else None


def _team_scores(a, st: Stitched, gt_path) -> dict | None:
    """Share of matched player-frames whose track's team is the player's (best home/away mapping)."""
    data = read_npz(gt_path, InputError, "ground-truth file")
    if "team" not in data:
        return None
    gt_team = np.asarray(data["team"]).astype(np.int64)[st.players]
    index = {int(t): k for k, t in enumerate(a.table.ids)}
    track_team = np.array([a.teams.team[index[int(t)]] for t in st.track_ids])
    pred = track_team[st.owner[st.on]]
    truth = np.repeat(gt_team[:, None], st.on.shape[1], 1)[st.on]
    best = None
    for home in (0, 1):
        want = np.where(truth == GT_OTHER, OTHER, np.where(truth == home, HOME, AWAY))
        share = float(np.mean(pred == want)) if len(pred) else None
        if best is None or (share or 0) > (best["accuracy"] or 0):
            best = {"accuracy": share, "frames": len(pred), "home_is_gt_team": home}
    return best


def _body_scores(result_dir, gt_path, st: Stitched, m_pred, m_gt, cfg, table, sel) -> bool:
    """Body metrics of the stitched tracks and of the truth's joints on the same frames into
    `table` (steps, cadence, stride, jumps, lean: _gt and _pred columns); False without bodies."""
    bodies = body_stamps(result_dir / "bodies.npz")
    gt = read_npz(gt_path, InputError, "ground-truth file")
    if bodies is None or "joints" not in gt:
        return False
    stamps = bodies[1]
    joints = dict(iter_joints(result_dir / "bodies.npz", st.track_ids))  # a short session's, to stitch
    pred_stamps = read(result_dir / "tracks.csv").timestamps_ns[np.maximum(st.p_idx, 0)]
    b_frame = np.searchsorted(stamps, pred_stamps)
    b_ok = (st.p_idx >= 0) & (b_frame < len(stamps))
    b_ok[b_ok] &= stamps[b_frame[b_ok]] == pred_stamps[b_ok]
    P, T = st.on.shape
    pj = np.full((P, T, 24, 3), np.nan)
    for p, j in zip(*np.nonzero(st.on & b_ok[None])):
        tid = int(st.track_ids[st.owner[p, j]])
        if tid in joints:
            pj[p, j] = joints[tid][b_frame[j]]
    gj = np.where(st.on[..., None, None], gt["joints"][st.players][:, st.g_idx], np.nan)
    vel = lambda m: np.stack([_velocity(m, int(i), st.t) for i in st.players])
    mp = body_metrics(pj, st.t, vel(m_pred), cfg.body, cfg.kinematics.max_gap_s)
    mg = body_metrics(gj, st.t, vel(m_gt), cfg.body, cfg.kinematics.max_gap_s)
    for c in mp:
        table[f"{c}_gt"] = mg[c][sel]
        table[f"{c}_pred"] = mp[c][sel]
    return True


def _velocity(m: Motion, pid: int, t: np.ndarray) -> np.ndarray:
    """(T, 2) player pid's velocity at times t (NaN outside its samples' span)."""
    out = np.full((len(t), 2), np.nan)
    hit = np.flatnonzero(m.ids == pid)
    if not len(hit):
        return out
    k = int(hit[0])
    s = slice(m.start[k], m.start[k + 1])
    ok = (t >= m.t[s][0]) & (t <= m.t[s][-1]) if m.start[k + 1] > m.start[k] else np.zeros(len(t), bool)
    for c in range(2):
        out[ok, c] = np.interp(t[ok], m.t[s], m.velocity[s, c])
    return out


def _summary(table: pd.DataFrame, d, d_all, speed_err, team, bodies, st: Stitched) -> dict:
    """The headline scores and the share of players meeting each FIFA-style target."""
    g, p = table["distance_m_gt"], table["distance_m_pred"]
    rel = (p - g).abs() / g.where(g > 0)
    bands = [c[:-3] for c in table.columns if c.startswith("band") and c.endswith("_gt")]
    band_ok = np.ones(len(table), bool)
    for b in bands:
        e = (table[f"{b}_pred"] - table[f"{b}_gt"]).abs()
        band_ok &= (e <= 10.0) | (e <= 0.05 * table[f"{b}_gt"])
    top = (table["top_speed_mps_pred"] - table["top_speed_mps_gt"]).abs()
    sprints = table["sprints_pred"] == table["sprints_gt"]
    out = {
        "players": len(st.players),
        "tracks": len(st.track_ids),
        "matched_tracks": len(st.match),
        "player_frames": int(st.on.sum()),
        "coverage": round(float(st.on.sum() / max(st.truth_frames, 1)), 4),
        "position_rmse_m": _rms(d_all),
        "position_bias_m": [float(v) for v in d.mean(0)] if len(d) else None,
        "speed_rmse_mps": _rms(speed_err),
        "speed_bias_mps": float(speed_err.mean()) if len(speed_err) else None,
        "distance_error_pct_mean": float(100 * rel.mean()),
        "distance_error_pct_max": float(100 * rel.max()),
        "distance_within_2pct": float((rel <= 0.02).mean()),
        "bands_within_5pct_or_10m": float(band_ok.mean()),
        "top_speed_error_mps_mean": float(top.mean()),
        "top_speed_error_mps_max": float(top.max()),
        "top_speed_within_0.3": float((top <= 0.3).mean()),
        "sprints_exact": float(sprints.mean()),
        "sprints_gt": int(table["sprints_gt"].sum()),
        "sprints_pred": int(table["sprints_pred"].sum()),
        "team": team,
    }
    if bodies:
        sg, sp = table["steps_gt"], table["steps_pred"]
        srel = (sp - sg).abs() / sg.where(sg > 0)
        out.update(
            {
                "steps_error_pct_mean": float(100 * srel.mean()),
                "steps_error_pct_max": float(100 * srel.max()),
                "steps_within_5pct": float((srel <= 0.05).mean()),
                "steps_gt": int(sg.sum()),
                "steps_pred": int(sp.sum()),
            }
        )
        for c, unit in (("cadence_spm", "pct"), ("stride_m", "pct"), ("jump_height_m", "m"), ("lean_deg", "deg")):
            e = (table[f"{c}_pred"] - table[f"{c}_gt"]).abs()
            e = (100 * e / table[f"{c}_gt"].abs()) if unit == "pct" else e
            e = e[np.isfinite(e)]
            out[f"{c}_error_{unit}_mean"] = float(e.mean()) if len(e) else None
        out.update(
            {
                "jumps_exact": float((table["jumps_pred"] == table["jumps_gt"]).mean()),
                "jumps_gt": int(table["jumps_gt"].sum()),
                "jumps_pred": int(table["jumps_pred"].sum()),
            }
        )
    return out


def bland_altman_figure(table: pd.DataFrame):
    """Bland-Altman panels (mean of the two against prediction - truth, bias and 95 % limits)
    for total distance, high-speed distance (the last two bands), top speed and, with bodies, steps."""
    import matplotlib.pyplot as plt

    bands = sorted(c[:-3] for c in table.columns if c.startswith("band") and c.endswith("_gt"))
    hs_gt = table[[f"{b}_gt" for b in bands[-2:]]].sum(axis=1)
    hs_pred = table[[f"{b}_pred" for b in bands[-2:]]].sum(axis=1)
    panels = [
        ("total distance, m", table["distance_m_gt"], table["distance_m_pred"]),
        (f"distance in {' + '.join(bands[-2:])}, m", hs_gt, hs_pred),
        ("top speed, m/s", table["top_speed_mps_gt"], table["top_speed_mps_pred"]),
    ]
    if "steps_gt" in table:
        panels.append(("steps", table["steps_gt"].astype(float), table["steps_pred"].astype(float)))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6))
    for ax, (name, g, p) in zip(np.atleast_1d(axes), panels):
        mean, diff = (g + p) / 2, p - g
        bias, sd = diff.mean(), diff.std(ddof=1) if len(diff) > 1 else 0.0
        ax.scatter(mean, diff, s=14)
        for y, style in ((bias, "-"), (bias + 1.96 * sd, "--"), (bias - 1.96 * sd, "--")):
            ax.axhline(y, color="k", ls=style, lw=0.8)
        ax.set_title(f"{name}\nbias {bias:+.3g}, 95 % limits ±{1.96 * sd:.3g}", fontsize=9)
        ax.set_xlabel("mean of prediction and truth")
        ax.set_ylabel("prediction - truth")
    fig.tight_layout()
    return fig


def format_summary(s: dict) -> str:
    f = lambda v: "n/a" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))
    rows = [
        ("players / tracks / matched", f"{s['players']} / {s['tracks']} / {s['matched_tracks']}"),
        ("player-frames (coverage)", f"{s['player_frames']} ({100 * s['coverage']:.1f} %)"),
        ("position RMSE m", f(s["position_rmse_m"])),
        ("position bias m (x, y)", ", ".join(f"{v:+.3f}" for v in s["position_bias_m"] or [])),
        ("speed RMSE m/s", f(s["speed_rmse_mps"])),
        ("speed bias m/s", f(s["speed_bias_mps"])),
        ("distance error % mean / max", f"{s['distance_error_pct_mean']:.2f} / {s['distance_error_pct_max']:.2f}"),
        ("players: distance within 2 %", f"{100 * s['distance_within_2pct']:.0f} %"),
        ("players: every band within 5 % or 10 m", f"{100 * s['bands_within_5pct_or_10m']:.0f} %"),
        ("top-speed error m/s mean / max", f"{s['top_speed_error_mps_mean']:.3f} / {s['top_speed_error_mps_max']:.3f}"),
        ("players: top speed within 0.3 m/s", f"{100 * s['top_speed_within_0.3']:.0f} %"),
        (
            "players: sprint count exact",
            f"{100 * s['sprints_exact']:.0f} % ({s['sprints_pred']} vs {s['sprints_gt']} sprints)",
        ),
    ]
    if s["team"]:
        rows.append(
            ("team correct, matched player-frames", f"{100 * s['team']['accuracy']:.2f} % of {s['team']['frames']}")
        )
    if "steps_gt" in s:
        rows += [
            ("step-count error % mean / max", f"{s['steps_error_pct_mean']:.2f} / {s['steps_error_pct_max']:.2f}"),
            (
                "players: steps within 5 %",
                f"{100 * s['steps_within_5pct']:.0f} % ({s['steps_pred']} vs {s['steps_gt']} steps)",
            ),
            (
                "cadence / stride error % mean",
                f"{f(s['cadence_spm_error_pct_mean'])} / {f(s['stride_m_error_pct_mean'])}",
            ),
            (
                "players: jump count exact",
                f"{100 * s['jumps_exact']:.0f} % ({s['jumps_pred']} vs {s['jumps_gt']} jumps)",
            ),
            (
                "jump height error m / sprint lean error deg",
                f"{f(s['jump_height_m_error_m_mean'])} / {f(s['lean_deg_error_deg_mean'])}",
            ),
        ]
    rows += [
        (f"speed RMSE {b['band']}", f"{f(b['speed_rmse_mps'])} ({b['frames']} frames)") for b in s["speed_by_band"]
    ]
    return "\n".join(f"{k:42s} {v}" for k, v in rows)


def write_physical_report(result: dict, path: str | Path, gt: str, pred: str) -> None:
    """The scores, the per-player table and the Bland-Altman plots: .html one self-contained page,
    otherwise markdown with the plot as a PNG beside it."""
    import matplotlib

    matplotlib.use("Agg")
    from sportcap.analytics.report import figure_html, table_html

    path = Path(path)
    fig = bland_altman_figure(result["players"])
    text = format_summary(result["summary"])
    if path.suffix.lower() in (".html", ".htm"):
        import html

        page = (
            f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>physical evaluation</title></head><body>'
            f"<h1>Physical evaluation</h1><p>Ground truth {html.escape(gt)}, prediction {html.escape(pred)}.</p>"
            f"<pre>{html.escape(text)}</pre><h2>Bland-Altman</h2>{figure_html(fig, 'Bland-Altman plots')}"
            f"<h2>Players</h2>{table_html(result['players'])}</body></html>"
        )
        with atomic_path(path) as tmp:
            tmp.write_text(page, encoding="utf-8")
        return
    png = path.with_suffix(".png")
    with atomic_path(png) as tmp:
        fig.savefig(tmp, dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    md = (
        f"# Physical evaluation\n\nGround truth `{gt}`, prediction `{pred}`.\n\n```\n{text}\n```\n\n"
        f"![Bland-Altman]({png.name})\n\n{_markdown(result['players'])}\n"
    )
    with atomic_path(path) as tmp:
        tmp.write_text(md)


def _markdown(df: pd.DataFrame) -> str:
    cell = lambda v: "" if pd.isna(v) else (f"{v:.3f}" if isinstance(v, (float, np.floating)) else str(v))
    lines = ["| " + " | ".join(df.columns) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in df.itertuples(index=False)]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sportcap eval --physical",
        description="Score a result's physical, body and team "
        "metrics against the simulator's ground truth (FIFA quality programme style).",
    )
    p.add_argument("--gt", required=True, help="ground truth gt.npz of `sportcap simulate`")
    p.add_argument("--pred", required=True, help="result folder of `sportcap process`")
    p.add_argument("--config", default=None, help="analytics YAML or a name in configs/analytics (default: default)")
    p.add_argument(
        "--gate",
        type=float,
        default=1.0,
        metavar="M",
        help="largest mean distance of a track-player match (default 1.0)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument(
        "--out", metavar="REPORT", help="also write a report: .html (one page) or .md (with a PNG beside it)"
    )
    return p


def main_physical(argv: list[str]) -> int:
    """Run `sportcap eval --physical` with argv (without --physical); returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        if not Path(args.gt).is_file():
            raise InputError(f"{args.gt}: no such file")
        result = evaluate_physical(args.gt, args.pred, args.config, args.gate)
        if args.out:
            write_physical_report(result, args.out, args.gt, args.pred)
    except SportcapError as e:
        print(f"sportcap eval --physical: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        print(f"sportcap eval --physical: {args.out}: cannot write the report ({e.strerror or e})", file=sys.stderr)
        return 1
    s = result["summary"]
    print(json.dumps(s, indent=1) if args.json else format_summary(s))
    return 0
