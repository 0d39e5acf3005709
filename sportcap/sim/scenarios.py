"""The simulator's scenarios by name and the sport each is played on (its venue), importable
without numpy so that the command line's parser can offer them (sportcap/sim/play.py plays them)."""

SPORT = {
    "open": "football", "corner": "football", "basketball": "basketball", "fifa-drill": "football",
    "screens": "basketball", "post-up": "basketball", "rebound": "basketball",
    "free-kick": "football", "celebration": "football",
}
SCENARIOS = tuple(SPORT)
