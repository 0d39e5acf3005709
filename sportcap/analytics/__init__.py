"""The analyst's layer: physical metrics, body metrics, teams and team shape from a result folder.

Pure functions on arrays (units and shapes in their docstrings), by module: kinematics (speed and
acceleration from tracks), physical (distance, speed bands, efforts, metabolic power), body
(steps, jumps, lean from the captured bodies), teams (kick-off halves, chains, roster), shape
(team shape per frame), report (report.html); pipeline reads a result folder and writes
players.csv, team.csv and report.html. docs/analytics.md defines every metric.

    from sportcap.analytics import run
    summary = run("out/session", None)  # configs/analytics/default.yaml
"""

from sportcap.analytics.pipeline import run

__all__ = ["run"]
