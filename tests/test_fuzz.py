"""tools/fuzz_logs.py, a short seeded run: every corrupted log is processed and marked, or
refused in one line; none exits 0 without results, none ends in a traceback."""

import json

from conftest import load_tool

fuzz = load_tool("fuzz_logs")

CASES = ["truncated at 50%", "bit flips in a chunk", "stored out of order", "every message twice", "no z field",
         "huge coordinates", "no sensor poses", "random bytes"]


def test_a_seeded_fuzz_run(tiny_session, tmp_path, capsys):
    rows = fuzz.fuzz(tiny_session / "session.mcap", tmp_path / "work", seed=3, cases=CASES)
    capsys.readouterr()
    by = {r["case"]: r for r in rows}
    assert [r["case"] for r in rows] == ["clean", *CASES]
    assert all(r["outcome"] in fuzz.ACCEPTED for r in rows), fuzz.table(rows)
    assert all("Traceback" not in r["message"] for r in rows)
    clean = by["clean"]
    assert clean["outcome"] == "processed" and clean["frames"] == 20 and clean["outputs"] == "complete"
    for name in ("truncated at 50%", "bit flips in a chunk"):  # the good part processed, the result marked
        r = by[name]
        assert r["outcome"] == "processed, marked" and 0 < r["frames"] < 20, r
    for name in ("stored out of order", "every message twice", "huge coordinates"):  # nothing lost
        assert by[name]["outcome"] == "processed" and by[name]["frames"] == 20, by[name]
    for name, says in (("no z field", "a point cloud without z"), ("no sensor poses", "no pose for any sensor"),
                       ("random bytes", "not a recording sportcap reads")):
        r = by[name]
        assert r["outcome"] == "refused, one line" and r["outputs"] == "absent" and says in r["message"], r
    ordered = json.loads((tmp_path / "work" / "clean-out" / "summary.json").read_text())
    shuffled = json.loads((tmp_path / "work" / "stored-out-of-order-out" / "summary.json").read_text())
    assert shuffled["tracks"] == ordered["tracks"] and shuffled["frames"] == ordered["frames"]
    table = fuzz.table(rows)
    assert table.count("\n") == len(rows) + 2 and "| truncated at 50% | 1 | processed, marked |" in table
