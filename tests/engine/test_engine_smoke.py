from engine_helpers import built, counts, run

ALL = {"gen", "mid", "leaf", "side", "fan[a]", "fan[b]", "shardy"}


def test_copied_project_is_up_to_date(proj):
    rec = run(proj)
    assert rec["_code"] == 0, rec["_err"]
    assert built(rec) == set()
    assert set(rec["stages"]) == ALL
    assert counts(proj) == {}
