"""`wievle bench reliability` (studies/reliability.py): a small version of every campaign,
the mutation generator against hand-written expectations, and the summary written from the
numbers."""

from wievle_ocp.scenario import SCENARIO_DIR
from wievle_ocp.studies.reliability import campaign, malformed_case, mutations, names_field, summary

TEXT = """name = "t"
duration = 2.5
[initial]
pose = [0.0, 1.0, 5.0, 0.0]
[[fault]]
at = 1
"""


def test_mutations_name_the_field_they_break():
    got = {(field, what) for _, field, what in mutations(TEXT)}
    assert got == {
        ("namex", "typo"), ("durationx", "typo"), ("duration", "string"),
        ("duration", "nan"), ("duration", "inf"), ("initial.posex", "typo"),
        ("initial.pose", "short vector"), ("atx", "typo"), ("at", "string"),
    }
    text = dict(((f, w), t) for t, f, w in mutations(TEXT))
    assert "pose = [0.0, 1.0, 5.0]\n" in text[("initial.pose", "short vector")]
    assert 'duration = "2.5"\n' in text[("duration", "string")]


def test_a_file_that_loads_or_a_message_without_the_field_is_not_counted():
    good = (SCENARIO_DIR / "hover.toml").read_text()
    assert malformed_case(("scenario", "h.toml", good, "duration", "none"))["message"] == \
        "accepted"
    bad = good.replace("duration = 60.0", "duration = nan")
    hit = malformed_case(("scenario", "h.toml", bad, "duration", "nan"))
    assert hit["rejected"] and hit["names_field"]
    miss = malformed_case(("scenario", "h.toml", bad, "reference.kind", "nan"))
    assert miss["rejected"] and not miss["names_field"]


def test_a_message_names_the_field_as_a_token():
    assert names_field("f.toml: reference.vlaue: unknown key", "reference.vlaue")
    assert names_field("f.toml: preset/params: p.toml (overrides): hydrostaticsx: unknown "
                       "key", "params.hydrostaticsx")
    assert not names_field("f.toml: reference.values: unknown key", "reference.value")
    assert not names_field("f.toml: hydrostaticsx: unknown key", "params.hydrostaticsx")


def test_a_small_campaign_of_each_kind():
    report = campaign(4, jobs=1, malformed=30, nees_runs=1, solver_runs=1, soak_runs=1,
                      controllers=["pid", "open-loop"], surface=["pid"])
    s = report["scenarios"]
    assert (s["runs"], s["exceptions"], s["violations"]) == (5, 0, 0)
    assert s["steps"] >= 100 * 100          # the 100 s soak run alone at 100 Hz
    m = report["malformed"]
    assert m["tried"] == 30 and m["rejected_naming_field"] == 30, m["misses"]
    v = report["solver"]
    assert v["injected"] >= 1 and v["caught"] == v["injected"]
    assert report["nees"]["in_band_min"] >= 0.9
    text = summary(report)
    assert "5 runs" in text and "30 tried, 30 rejected, 30 with one line" in text
    assert f"{v['injected']} in 1 runs, {v['caught']} caught" in text
    rate = report["surface"]["pid"]["thrust_rate_rms_n_s"]
    assert rate < 1.0 and f"pid {rate:.3g} N/s" in text
