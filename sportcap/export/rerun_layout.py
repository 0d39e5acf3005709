"""The Rerun viewer layout saved in session.rrd and analytics.rrd (`default_blueprint`), and the
conventions the two recordings share so that they open as one: the timelines (`set_time`), the
colour form, the label height, the series names and how often the writers flush.

The layout: the 3D view from a high broadcast camera's place (`broadcast_eye`), beside it the
speed plot, then distance, team shape (of analytics.rrd) and track count as tabs, then the table
of `analytics/table` at the time cursor; the time panel paused on the frame timeline at the first
frame, the blueprint and selection panels collapsed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

# Stamps from 2000-01-01 on are read as Unix-epoch time, earlier ones as time since the start.
EPOCH_FROM_NS = 946_684_800 * 1_000_000_000
LABEL_LIFT_M = 0.35  # a player's marker and label this far above his head
SERIES = ("speed", "distance")  # the per-player time series, under analytics/<series>/<id>

# A file sink with a footer keeps every chunk's entry of the footer's manifest in memory until the
# file closes (up to about 10 kB for a player's skeleton chunk), and each chunk costs file space.
# The default batcher (a 0.2 s tick) makes a chunk per entity every few frames at pipeline rates,
# about 1 GB of each over a match; flushing every 100 frames ourselves makes one chunk per entity
# per flush, which leaves the footer's entries as what this writer's memory grows by (up to about
# 2 kB a frame with 22 players, tools/bench_rrd_memory.py; nothing with write_footer=False).
# Flushing less often trades fewer entries for larger batches held in memory (300 frames: less
# than half the growth, 30 MB more to start with), so it is 100.
FLUSH_EVERY_FRAMES = 100

_BACKGROUND_RGB = (38, 44, 40)  # the 3D view's background: a dark pitch green-grey


def rgba32(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 -> (N,) uint32 0xRRGGBBAA, opaque: the form rerun takes without converting."""
    c = rgb.astype(np.uint32)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(0xFF)


def broadcast_eye(bounds: Sequence[float]) -> rrb.EyeControls3D:
    """The view of a field with bounds (xmin, xmax, ymin, ymax) from a high broadcast camera's
    place: on the halfway line, behind the y = ymin touchline by half the length and raised 60 %
    of it, looking at the centre, z up: the whole field in view at the viewer's 55-degree field
    of view in a view at least 1.3 times as wide as high."""
    xmin, xmax, ymin, ymax = (float(b) for b in bounds)
    length, cx, cy = xmax - xmin, (xmin + xmax) / 2, (ymin + ymax) / 2
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=(cx, ymin - 0.5 * length, 0.6 * length),
        look_target=(cx, cy, 0.0), eye_up=(0.0, 0.0, 1.0),
    )


def default_blueprint(bounds: Sequence[float] | None = None) -> rrb.Blueprint:
    """The layout saved in the file (module docstring); bounds (xmin, xmax, ymin, ymax) of the
    field place the camera (None: rerun's own framing)."""
    no_legend = rrb.PlotLegend(visible=False)  # one line per player: the names show on hover
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name="Pitch", origin="/", contents=["+ /**", "- /analytics/**", "- /stats/**"],
                eye_controls=None if bounds is None else broadcast_eye(bounds),
                line_grid=rrb.LineGrid3D(visible=False), background=_BACKGROUND_RGB,
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Speed (m/s)", origin="/analytics/speed", plot_legend=no_legend),
                rrb.Tabs(
                    rrb.TimeSeriesView(name="Distance (m)", origin="/analytics/distance", plot_legend=no_legend),
                    rrb.TimeSeriesView(name="Team shape", origin="/analytics/team"),
                    rrb.TimeSeriesView(name="Confirmed tracks", origin="/stats"),
                ),
                rrb.DataframeView(name="Players", origin="/analytics/table",
                                  query=rrb.archetypes.DataframeQuery(timeline="frame", apply_latest_at=True,
                                                                      auto_scroll=True)),
                row_shares=[2, 2, 2],
            ),
            column_shares=[2, 1],
        ),
        rrb.TimePanel(state="collapsed", timeline="frame", play_state="paused"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def set_time(rec: rr.RecordingStream, frame: int, stamp_ns: int, epoch: bool) -> None:
    """Both timelines at a frame: `frame`, and `time` as a timestamp (epoch) or a duration."""
    rec.set_time("frame", sequence=frame)
    if epoch:
        rec.set_time("time", timestamp=np.datetime64(stamp_ns, "ns"))
    else:
        rec.set_time("time", duration=np.timedelta64(stamp_ns, "ns"))
