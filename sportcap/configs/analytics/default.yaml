# sportcap analytics: the physical, body and team metrics of a processed session (players.csv,
# team.csv, report.html). A file holds only the keys it changes, in the sections kinematics,
# physical, body, teams, shape and report; sportcap/analytics/config.py declares every key with
# its default, bounds and meaning, and docs/analytics.md defines every metric.
{}
