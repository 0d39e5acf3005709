"""report.html: one self-contained page (PNG figures inlined as base64, no script, no network)
with the session's tables, per-player speed-band bars, speed over time, mplsoccer heatmaps and
the team-shape plots."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np
import pandas as pd

TEAM_COLOURS = {"home": "#1f77b4", "away": "#d62728", "other": "#7f7f7f"}
HEAT_MAPS = {"home": "Blues", "away": "Reds", "other": "Greys"}
BAND_COLOURS = ("#c6dbef", "#6baed6", "#fdae6b", "#f16913", "#a50f15")
DPI = 80
_CSS = """body{font-family:sans-serif;margin:24px;color:#222;max-width:1400px}
table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#eee}td.l,th.l{text-align:left}img{max-width:100%}h2{margin-top:32px}.warn{color:#a50}"""


def figure_html(fig, alt: str) -> str:
    """A matplotlib figure as an inline PNG <img> (the figure is closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}">'


def table_html(df: pd.DataFrame, left: tuple[str, ...] = ()) -> str:
    """A DataFrame as an HTML table: floats to 2 decimals, missing values blank, the `left`
    columns left-aligned."""

    def cell(v):
        if v is None or v is pd.NA or (isinstance(v, float) and not np.isfinite(v)):
            return ""
        return f"{v:.2f}" if isinstance(v, (float, np.floating)) else html.escape(str(v))

    head = "".join(f'<th class="{"l" if c in left else ""}">{html.escape(str(c))}</th>' for c in df.columns)
    rows = "".join(
        "<tr>"
        + "".join(f'<td class="{"l" if c in left else ""}">{cell(v)}</td>' for c, v in zip(df.columns, r))
        + "</tr>"
        for r in df.itertuples(index=False)
    )
    return f'<div style="overflow-x:auto"><table><tr>{head}</tr>{rows}</table></div>'


def player_label(row) -> str:
    jersey = "" if pd.isna(row.jersey) else f" #{int(row.jersey)}"
    name = f" {row.name}" if isinstance(row.name, str) and row.name else ""
    return f"{int(row.track_id)} {row.team}{jersey}{name}"


def shown_players(players: pd.DataFrame, min_time_s: float, most: int) -> pd.DataFrame:
    """The players drawn: on the pitch at least min_time_s, the longest on first, at most `most`,
    then in track order."""
    p = players[players["time_on_s"] >= min_time_s].sort_values("time_on_s", ascending=False, kind="stable")
    return p.head(most).sort_values("track_id")


def session_table(players: pd.DataFrame) -> pd.DataFrame:
    """Totals per team: tracks, time on, distance, bands, sprints, accelerations, decelerations."""
    bands = [c for c in players.columns if c.startswith("band")]
    sums = ["time_on_s", "distance_m", *bands, "sprints", "accelerations", "decelerations"]
    g = players.groupby("team", sort=True)
    out = g[sums].sum()
    out.insert(0, "tracks", g.size())
    out["top_speed_mps"] = g["top_speed_mps"].max()
    return out.reset_index()


def _bands_figure(p: pd.DataFrame):
    import matplotlib.pyplot as plt

    bands = [c for c in p.columns if c.startswith("band")]
    fig, ax = plt.subplots(figsize=(9, 0.28 * len(p) + 1.2))
    left = np.zeros(len(p))
    labels = [player_label(r) for r in p.itertuples()]
    for i, b in enumerate(bands):
        v = p[b].to_numpy(float)
        ax.barh(labels, v, left=left, color=BAND_COLOURS[i % len(BAND_COLOURS)], label=b)
        left += v
    ax.invert_yaxis()
    ax.set_xlabel("distance, m")
    ax.legend(ncol=len(bands), fontsize=8, loc="lower right")
    return fig


def _speed_figure(a, p: pd.DataFrame):
    """Players x time raster of the mean speed per second (km/h)."""
    import matplotlib.pyplot as plt

    m = a.motion
    end = float(m.t.max()) if len(m.t) else 1.0
    bins = np.arange(0.0, end + 1.0, 1.0)
    index = {int(t): k for k, t in enumerate(m.ids)}
    raster = np.full((len(p), len(bins) - 1), np.nan)
    for row, tid in enumerate(p["track_id"].tolist()):
        k = index[tid]
        s = slice(m.start[k], m.start[k + 1])
        total, _ = np.histogram(m.t[s], bins, weights=m.speed[s] * 3.6)
        n, _ = np.histogram(m.t[s], bins)
        raster[row] = np.where(n > 0, total / np.maximum(n, 1), np.nan)
    fig, ax = plt.subplots(figsize=(11, 0.25 * len(p) + 1.5))
    im = ax.imshow(
        raster,
        aspect="auto",
        interpolation="nearest",
        cmap="viridis",
        vmin=0,
        vmax=32,
        extent=(bins[0], bins[-1], len(p) - 0.5, -0.5),
    )
    ax.set_yticks(range(len(p)), [player_label(r) for r in p.itertuples()], fontsize=7)
    ax.set_xlabel("time, s")
    fig.colorbar(im, ax=ax, label="speed, km/h", pad=0.01)
    return fig


def _heatmap_figure(a, p: pd.DataFrame, bins: tuple[int, int]):
    """One mplsoccer pitch per player: seconds spent per cell."""
    from mplsoccer import Pitch

    L, W = a.pitch
    pitch = Pitch(pitch_type="custom", pitch_length=L, pitch_width=W, line_color="#555", linewidth=0.8)
    cols = 4
    rows = max(1, -(-len(p) // cols))
    fig, axes = pitch.grid(
        nrows=rows,
        ncols=cols,
        figheight=2.3 * rows + 0.6,
        grid_height=0.92,
        title_height=0.03,
        endnote_height=0.0,
        axis=False,
        space=0.12,
    )
    axes = np.atleast_1d(axes["pitch"]).ravel()
    t = a.table
    index = {int(i): k for k, i in enumerate(t.ids)}
    dt = a.motion.dt
    for ax, r in zip(axes, p.itertuples()):
        k = index[int(r.track_id)]
        s = slice(t.start[k], t.start[k + 1])
        x, y = np.clip(t.xy[s, 0] + L / 2, 0, L), np.clip(t.xy[s, 1] + W / 2, 0, W)
        stats = pitch.bin_statistic(x, y, values=np.full(len(x), dt), statistic="sum", bins=bins)
        stats["statistic"] = np.where(stats["statistic"] > 0, stats["statistic"], np.nan)  # cells never visited: pitch
        pitch.heatmap(stats, ax=ax, cmap=HEAT_MAPS.get(r.team, "Greys"), edgecolors="none")
        ax.set_title(player_label(r), fontsize=8)
    for ax in axes[len(p) :]:
        ax.remove()
    return fig


def _shape_figure(a):
    import matplotlib.pyplot as plt

    team = a.team
    panels = [
        ("width_m", "width, m"),
        ("length_m", "length, m"),
        ("hull_area_m2", "convex hull, m²"),
        ("defensive_line_m", "defensive line from own goal, m"),
    ]
    gaps = [c for c in team.columns if c.startswith("line_gap")]
    panels += [(c, f"distance between lines {c[8:-2]} and {int(c[8:-2]) + 1}, m") for c in gaps]
    fig, axes = plt.subplots(len(panels), 1, figsize=(11, 1.7 * len(panels)), sharex=True)
    for ax, (col, label) in zip(np.atleast_1d(axes), panels):
        for name, g in team.groupby("team"):
            sec = np.floor(g["t_s"].to_numpy())
            s = pd.Series(g[col].to_numpy()).groupby(sec).mean()  # one value a second
            ax.plot(s.index, s.to_numpy(), color=TEAM_COLOURS.get(name, "k"), label=name, lw=1)
        ax.set_ylabel(label, fontsize=8)
    np.atleast_1d(axes)[0].legend(fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel("time, s")
    return fig


def _positions_figure(a, p: pd.DataFrame):
    """Mean position of each shown player on the pitch, with each team's hull of them."""
    from mplsoccer import Pitch
    from scipy.spatial import ConvexHull

    L, W = a.pitch
    pitch = Pitch(pitch_type="custom", pitch_length=L, pitch_width=W, line_color="#555")
    fig, ax = pitch.draw(figsize=(8, 5.5))
    t = a.table
    index = {int(i): k for k, i in enumerate(t.ids)}
    for name in ("home", "away", "other"):
        rows = p[p["team"] == name]
        if rows.empty:
            continue
        xy = np.array([t.xy[t.start[index[int(i)]] : t.start[index[int(i)] + 1]].mean(0) for i in rows["track_id"]])
        xy = xy + [L / 2, W / 2]
        c = TEAM_COLOURS[name]
        pitch.scatter(xy[:, 0], xy[:, 1], ax=ax, s=120, color=c, edgecolors="k", zorder=3, label=name)
        for (x, y), tid in zip(xy, rows["track_id"]):
            ax.annotate(str(int(tid)), (x, y), fontsize=7, ha="center", va="center", color="w", zorder=4)
        if name != "other" and len(xy) >= 3:
            hull = ConvexHull(xy)
            pitch.polygon([xy[hull.vertices]], ax=ax, color=c, alpha=0.15)
    ax.legend(loc="upper left", fontsize=8)
    return fig


def write_report(a, path: str | Path) -> None:
    """report.html for an analytics.pipeline.Analysis `a` at path."""
    import matplotlib

    matplotlib.use("Agg")
    r = a.config.report
    min_time, most, bins = r.min_time_s, r.max_players, r.heatmap_bins
    p = shown_players(a.players, min_time, most)
    info = a.info
    facts = [
        ("log", info.get("log") or ""),
        ("venue", info["venue"]),
        ("frames", info["frames"]),
        ("duration", f"{info['duration_s']:.1f} s"),
        ("tracks", info["tracks"]),
        ("kick-off formations at", ", ".join(f"{t:.1f} s" for t in info["kickoffs_s"]) or "none found"),
        ("bodies", "yes" if info["bodies"] else "no (tracking only)"),
    ]
    parts = [
        f"<h1>Session report</h1><table>{''.join(f'<tr><th class=l>{k}</th><td class=l>{html.escape(str(v))}</td></tr>' for k, v in facts)}</table>"
    ]
    if a.warnings:
        parts.append(
            "<h2>Warnings</h2><ul>" + "".join(f'<li class="warn">{html.escape(w)}</li>' for w in a.warnings) + "</ul>"
        )
    parts.append("<h2>Teams</h2>" + table_html(session_table(a.players), left=("team",)))
    parts.append("<h2>Players</h2>" + table_html(a.players, left=("team", "team_source", "name")))
    if len(p):
        parts.append(
            f"<h2>Distance by speed band</h2><p>Players on the pitch at least {min_time:g} s (at most {most}).</p>"
            + figure_html(_bands_figure(p), "distance by speed band")
        )
        parts.append("<h2>Speed over time</h2>" + figure_html(_speed_figure(a, p), "speed over time"))
        parts.append(
            "<h2>Heatmaps</h2><p>Seconds spent per cell.</p>"
            + figure_html(_heatmap_figure(a, p, tuple(bins)), "heatmaps")
        )
        parts.append("<h2>Mean positions</h2>" + figure_html(_positions_figure(a, p), "mean positions"))
    if len(a.team):
        parts.append("<h2>Team shape</h2>" + figure_html(_shape_figure(a), "team shape"))
    page = (
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>sportcap session report</title><style>{_CSS}</style>'
        f"</head><body>{''.join(parts)}</body></html>"
    )
    Path(path).write_text(page, encoding="utf-8")
