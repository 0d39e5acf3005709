"""The pipeline as stages: each takes items one at a time with `push` and gives back what it has
finished (none, one, or several held back before), `flush` gives what it still holds at the end;
`Runner` passes every item through the stages in order and times each.

`sportcap process` (sportcap.pipeline) runs, per frame, in this order:

    Detect      Frame -> Detected
    Background  Detected -> Detected                 with session.rrd: its static scene
    Track       Detected -> (frame, det, tracks)
    Results     (frame, det, tracks) -> Tracked
    Stitch      Tracked -> Tracked                   --offline: ids with hindsight
    Capture     Tracked -> FrameResult               body capture on (off: the Tracked frame's result)
    Smooth      FrameResult -> FrameResult           body capture on
    Write       FrameResult -> FrameResult           every output file
    Analyse     FrameResult -> nothing               analytics on: the tables analysed at flush

A new stage is one class with `name`, `push` and `flush`, put into the list that
sportcap.pipeline's `_stages` builds; `Runner` times it under its name.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import NamedTuple, Protocol

import numpy as np

from sportcap.errors import OutputError
from sportcap.records import FrameResult
from sportcap.sparkle.capture import track_points
from sportcap.track.offline import relabel


class Stage(Protocol):
    """One step of the pipeline. `name`: the key of `Timings` its time is counted under."""

    name: str

    def push(self, item) -> list:
        """Take the next item; returns the outputs now finished, in order (maybe none)."""

    def flush(self) -> list:
        """After the last item: the outputs still held, in order."""


class Timings:
    """Seconds spent per stage, summed over frames (the per_stage_ms of summary.json). ingest:
    waiting for the next frame; read_ahead: the reading thread's own time, overlapped with the
    other stages (0 when reading in the main thread); analytics: once, after the last frame (the
    per-frame figure spreads it). A stage with another name adds its own key."""

    KEYS = ("ingest", "detect", "track", "pose", "export", "analytics", "read_ahead")

    def __init__(self):
        self.seconds = dict.fromkeys(self.KEYS, 0.0)

    def add(self, name: str, seconds: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + seconds

    def per_frame_ms(self, n: int) -> dict[str, float]:
        return {k: round(v / max(n, 1) * 1000, 3) for k, v in self.seconds.items()}


_END = object()  # the end of a timed source


class Runner:
    """Passes items through `stages` in order, each stage's outputs being the next one's inputs,
    and adds each stage's time to `timings` under its name. `flush` flushes the stages in order,
    what each gives going through the stages after it, so every item reaches the end in order."""

    def __init__(self, stages: Sequence[Stage], timings: Timings):
        self.stages, self.timings = list(stages), timings

    def timed(self, items: Iterable, name: str = "ingest") -> Iterator:
        """`items`, the wait for each counted under `name` (the source of the items)."""
        it = iter(items)
        while True:
            t0 = time.perf_counter()
            item = next(it, _END)
            self.timings.add(name, time.perf_counter() - t0)
            if item is _END:
                return
            yield item

    def push(self, item) -> list:
        """One item through every stage; returns what comes out of the last."""
        return self._through(0, [item])

    def flush(self) -> list:
        out = []
        for i, stage in enumerate(self.stages):
            t0 = time.perf_counter()
            held = stage.flush()
            self.timings.add(stage.name, time.perf_counter() - t0)
            out += self._through(i + 1, held)
        return out

    def _through(self, start: int, items: list) -> list:
        for stage in self.stages[start:]:
            if not items:
                break
            t0 = time.perf_counter()
            items = [out for item in items for out in stage.push(item)]
            self.timings.add(stage.name, time.perf_counter() - t0)
        return items



class Each:
    """A stage without state: `fn(item)` is the one output of each item."""

    def __init__(self, name: str, fn: Callable):
        self.name, self._fn = name, fn

    def push(self, item) -> list:
        return [self._fn(item)]

    def flush(self) -> list:
        return []


class Detected(NamedTuple):
    frame: object  # records.Frame
    det: object  # detect.DetectorOutput: the detections and the frame's moving points


class Tracked(NamedTuple):
    """A frame's tracks and exported view, on its way to body capture."""

    stamp_ns: int  # the frame's observed time
    tracks: list  # the online tracker's TrackStates (before any offline renaming)
    result: FrameResult
    points: dict | None  # {track id: (n, 5) points} for body capture (sparkle.capture.track_points)


class Detect:
    """Frame -> Detected: the player candidates, with where the tracks are expected (from the
    second frame on)."""

    name = "detect"

    def __init__(self, detector, tracker):
        self._detector, self._tracker, self._first = detector, tracker, True

    def push(self, frame) -> list:
        _, predicted, _ = (None, None, None) if self._first else self._tracker.predict(frame.observed_ns)
        self._first = False
        return [Detected(frame, self._detector.detect(frame, predicted))]

    def flush(self) -> list:
        return []


class Background:
    """Detected -> Detected: session.rrd's static scene (export.scene.StaticBackground), picked
    from the first frames and written once (at the end for a log shorter than its wait)."""

    name = "detect"

    def __init__(self, rrd, pick):
        self._rrd, self._pick = rrd, pick

    def push(self, item: Detected) -> list:
        if self._pick is not None:
            frame, det = item
            pts = np.concatenate([s.points for s in frame.scans]) if frame.scans else np.zeros((0, 3), np.float32)
            if (cloud := self._pick.push(pts, det.moving_index, det.detections.position[:, :2])) is not None:
                self._rrd.write_static(cloud)
                self._pick = None
        return [item]

    def flush(self) -> list:
        if self._pick is not None and (cloud := self._pick.finish()) is not None:
            self._rrd.write_static(cloud)
        return []


class Track:
    """Detected -> (frame, det, tracks): the tracker's confirmed and lately lost tracks."""

    name = "track"

    def __init__(self, tracker):
        self._tracker = tracker

    def push(self, item: Detected) -> list:
        return [(*item, self._tracker.update(item.det.detections))]

    def flush(self) -> list:
        return []


class Results:
    """(frame, det, tracks) -> Tracked: the frame's FrameResult (numbered by time slot: a lost
    chunk leaves a gap) and, for body capture, each track's points with where its sensors stand
    (`poses`: the sensors' placements; None: no points)."""

    name = "pose"

    def __init__(self, poses: dict | None):
        self._poses = poses

    def push(self, item) -> list:
        frame, det, tracks = item
        fr = frame_result(frame.index, frame.observed_ns, det, tracks)
        points = None
        if self._poses is not None:
            times = np.concatenate([s.time_ns for s in frame.scans])[det.moving_index] if frame.scans else np.zeros(0, np.int64)
            at = np.array([self._poses[s.sensor].translation[:2] for s in frame.scans]).reshape(-1, 2)
            points = track_points(frame.observed_ns, times, det.moving_points, fr.point_track, tracks, at[det.moving_scan])
        return [Tracked(frame.observed_ns, tracks, fr, points)]

    def flush(self) -> list:
        return []


class Stitch:
    """Tracked -> Tracked, held back and renamed with hindsight (track.offline.Stitcher: tracker.
    offline), the result and points under the offline ids."""

    name = "pose"

    def __init__(self, stitcher):
        self.stitcher = stitcher

    def push(self, item: Tracked) -> list:
        return self._renamed(self.stitcher.push(item.stamp_ns, item.tracks, item))

    def flush(self) -> list:
        return self._renamed(self.stitcher.flush())

    @staticmethod
    def _renamed(done: list) -> list:
        out = []
        for item, mapping in done:  # mapping: {online id: offline id}
            result, points = relabel(item.result, item.points, mapping)
            out.append(item._replace(result=result, points=points))
        return out


class Capture:
    """Tracked -> FrameResult with its skeletons and bodies (sparkle.capture.Capture), held back
    until its windows are complete."""

    name = "pose"

    def __init__(self, capture):
        self._capture = capture

    def push(self, item: Tracked) -> list:
        return self._capture.push(item.result, item.points)

    def flush(self) -> list:
        return self._capture.flush()


class Smooth:
    """FrameResult -> FrameResult, the bodies smoothed over time (sparkle.smooth.Smoother)."""

    name = "pose"

    def __init__(self, smoother):
        self._smoother = smoother

    def push(self, item: FrameResult) -> list:
        return self._smoother.push(item)

    def flush(self) -> list:
        return self._smoother.flush()


class Write:
    """FrameResult -> the same, written by each writer; `flush` closes the writers (so that a
    write error stops the run before the result is committed). `ids`: the track ids written."""

    name = "export"

    def __init__(self, writers: list):
        self._writers = writers
        self.ids: set[int] = set()

    def push(self, item: FrameResult) -> list:
        self.ids.update(int(i) for i in item.track_ids)
        for w in self._writers:
            try:
                w.write(item)
            except OSError as e:  # disk full while writing: which file
                raise OutputError(f"{w.path}: {e.strerror or e}") from None
        return [item]

    def flush(self) -> list:
        for w in self._writers:
            w.close()
        return []


class Analyse:
    """The analytics of the written tables, once they are complete: `flush` (after Write's) calls
    `run(first stamp)` when some frame had a track, its answer kept as `info`."""

    name = "analytics"

    def __init__(self, run: Callable[[int], dict]):
        self._run = run
        self.first_ns: int | None = None
        self.tracked = False
        self.info: dict | None = None

    def push(self, item: FrameResult) -> list:
        self.first_ns = item.stamp_ns if self.first_ns is None else self.first_ns
        self.tracked = self.tracked or len(item.track_ids) > 0
        return []

    def flush(self) -> list:
        if self.tracked:
            self.info = self._run(self.first_ns)
        return []


def frame_result(frame: int, stamp_ns: int, det, tracks) -> FrameResult:
    """The frame's exported view: moving points tagged with the track their cluster fed (or was
    cut off)."""
    clusters = np.asarray(det.point_cluster)
    n = max([int(clusters.max(initial=-1)), *(c for t in tracks for c in t.clusters)]) + 1
    owner = np.full(n + 1, -1, dtype=np.int32)  # the last entry, owner[-1]: a point in no cluster
    for t in tracks:
        owner[list(t.clusters)] = t.track_id
    point_track = owner[clusters]
    k = len(tracks)
    arr = lambda f, shape: np.array([f(t) for t in tracks], dtype=np.float64).reshape(shape)  # noqa: E731
    return FrameResult(
        frame=frame, stamp_ns=int(stamp_ns), moving_points=det.moving_points, point_track=point_track,
        track_ids=np.array([t.track_id for t in tracks], dtype=np.int64),
        position=arr(lambda t: t.position, (k, 3)), velocity=arr(lambda t: t.velocity, (k, 2)),
        size=arr(lambda t: t.size, (k, 3)), n_points=np.array([t.n_points for t in tracks], dtype=np.int64),
        confidence=arr(lambda t: t.confidence, (k,)),
    )
