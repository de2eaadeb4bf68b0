"""The design command reproduces DESIGN section 5 (table and JSON)."""
import json
import math

import pytest

from pantograph_control import design_cli


@pytest.fixture(scope="module")
def report_json(tmp_path_factory):
    path = tmp_path_factory.mktemp("design") / "design.json"
    assert design_cli.main(["--json", str(path), "--quiet"]) == 0
    return json.loads(path.read_text())


def sig4(x):
    return float(f"{x:.4g}")


def test_json_reproduces_design_section_5(report_json):
    r = report_json
    a = r["analysis"]
    assert round(a["pole"], 2) == -22.78
    assert a["margins"]["phase_margin_deg"] == pytest.approx(86.17, abs=0.05)
    assert a["margins"]["gain_margin"] is None  # infinite
    assert a["pade1"]["margins"]["phase_margin_deg"] == pytest.approx(85.29, abs=0.05)
    assert round(a["pade1"]["margins"]["gain_margin"], 2) == 68.88
    assert a["sweep"]["min_phase_margin"] == pytest.approx(82.67, abs=0.1)
    assert round(a["sweep"]["min_gain_margin"], 2) == 44.08
    pv = r["pv"]["computed"]
    assert ((sig4(pv["zeta"]), sig4(pv["wn"]), round(pv["kp"], 3), sig4(pv["kv"]))
            == (0.8924, 23.21, 15.459, 0.5352))
    assert pv["margins"]["phase_margin_deg"] == pytest.approx(73.2, abs=0.1)
    assert r["pv"]["sensitivity"]["printed"]["S(0.5j)"] == pytest.approx(0.04, abs=0.003)
    assert r["pv"]["sensitivity"]["printed"]["T(50j)"] == pytest.approx(0.18, abs=0.01)
    sf = r["state_feedback"]
    assert [sig4(v) for v in sf["place_derivative"]["kx"]] == [19.25, 0.6376]
    assert sig4(sf["place_derivative"]["ki"]) == -95.12
    assert [sig4(v) for v in sf["place_luenberger"]["kx"]] == [117.6, 2.703]
    assert sig4(sf["place_luenberger"]["ki"]) == -1171.0
    obs = r["observers"]
    assert [sig4(v) for v in obs["luenberger_place"]["gain"]] == [477.2, 29130.0]
    assert obs["kalman"]["r"] == 0.1


def test_json_has_every_combination(report_json):
    loops = report_json["loops"]
    assert [(x["controller"], x["observer"]) for x in loops] == list(design_cli.COMBINATIONS)
    for x in loops:
        for tag in ("no_delay", "with_delay"):
            pm = x[tag]["margins"]["phase_margin_deg"]
            assert pm is not None and pm > 0  # every default combination is stable with its delays
        assert (x["with_delay"]["margins"]["phase_margin_deg"]
                < x["no_delay"]["margins"]["phase_margin_deg"])


def test_table_shows_computed_and_report_values(report_json):
    text = design_cli.format_report(report_json)
    for needle in ("15.459", "15.5 / 0.535", "[19.2529, 0.6376]", "[19.2522, 0.6374]", "82.67",
                   "44.08",
                   "477.22", "29129.4", "73.2"):
        assert needle in text, needle
    assert len(text.splitlines()) > 30


def test_options_and_errors(capsys):
    assert design_cli.main(["--gain", "1.6", "--quiet", "--no-sweep", "--json", "-"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"]["gain"] == 1.6
    assert out["pv"]["computed"]["kp"] < 15.459  # larger K, smaller gain for the same spec
    assert out["analysis"]["sweep"] is None
    assert design_cli.main(["--tau", "-1", "--quiet"]) == 2
    assert "time_constant" in capsys.readouterr().err
    assert design_cli.main(["--rate", "0", "--quiet"]) == 2
    assert not math.isnan(out["analysis"]["pole"])
