"""`rapid plan ...` through the real command line, and the published JSON Schema."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest

from rapid.cli import main
from rapid.plan import load_plan
from rapid.plan.schema import plan_json_schema
from rapid.plan.templates import ioniq5


@pytest.fixture()
def plan_file(tmp_path: Path) -> Path:
    out = tmp_path / "plan.json"
    assert main(["plan", "new", "--template", "ioniq5", "-o", str(out)]) == 0
    return out


def _break(plan_file: Path, edit) -> Path:
    doc = json.loads(plan_file.read_text())
    edit(doc)
    bad = plan_file.with_name("bad.json")
    bad.write_text(json.dumps(doc))
    return bad


def test_new_writes_the_template(plan_file: Path) -> None:
    assert load_plan(plan_file) == ioniq5()


def test_validate_ok(plan_file: Path, capsys) -> None:
    assert main(["plan", "validate", str(plan_file)]) == 0
    assert "ok: plan 'ioniq5', 12 steps, 235 parts" in capsys.readouterr().out


def _s(i, k):
    return lambda d: d["steps"][i]["parts"][k]


BROKEN = [
    ("wrong type", lambda d: d["steps"][1]["parts"][3]["pose"]["position"].update(z="high"),
     "steps[1].parts[3].pose.position.z"),
    ("missing field", lambda d: d["steps"][1]["parts"][3].pop("label"), "steps[1].parts[3].label"),
    ("non-unit quaternion", lambda d: d["steps"][1]["parts"][3]["pose"]["orientation"].update(w=0.5),
     "steps[1].parts[3].pose.orientation"),
    ("duplicate part id", lambda d: d["steps"][1]["parts"][3].update(id=d["steps"][0]["parts"][0]["id"]),
     "steps[1].parts[3].id"),
    ("unknown step reference", lambda d: d["steps"][4].update(requires=["s99"]), "steps[4].requires[0]"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "edit", "path"), BROKEN, ids=[b[0] for b in BROKEN])
def test_validate_broken_file(plan_file: Path, capsys, case, edit, path) -> None:
    bad = _break(plan_file, edit)
    assert main(["plan", "validate", str(bad)]) == 1
    err = capsys.readouterr().err
    assert path in err and "invalid plan" in err


def test_validate_console_script_exit_code(plan_file: Path) -> None:
    """The installed `rapid` script, as a user runs it."""
    bad = _break(plan_file, BROKEN[2][1])
    rapid = Path(sys.executable).with_name("rapid")
    res = subprocess.run([str(rapid), "plan", "validate", str(bad)], capture_output=True, text=True)
    assert res.returncode != 0
    assert "steps[1].parts[3].pose.orientation" in res.stderr
    assert "unit length" in res.stderr


def test_show_prints_steps_and_counts(plan_file: Path, capsys) -> None:
    assert main(["plan", "show", str(plan_file)]) == 0
    out = capsys.readouterr().out
    assert "large cover screws" in out and "68 of 70" in out and "battery modules" in out
    assert "12 steps, 235 parts" in out


def test_schema_validates_the_template_and_rejects_bad_types(tmp_path: Path, capsys) -> None:
    assert main(["plan", "schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema == json.loads(json.dumps(plan_json_schema()))
    jsonschema.Draft202012Validator.check_schema(schema)
    doc = json.loads(ioniq5().to_json())
    jsonschema.validate(doc, schema)
    for edit, _path in [(b[1], b[2]) for b in BROKEN[:2]]:
        bad = json.loads(json.dumps(doc))
        edit(bad)
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema)


def test_import_export_arpa_cli(tmp_path: Path, capsys) -> None:
    src = tmp_path / "inv.json"
    inventory = {
        "Nut_0": {"location": [0.98, 0.53, 0.855], "is_removed": True},
        "Screw_1": {"location": [0.84, 0.56, 0.855], "is_removed": False},
    }
    src.write_text(json.dumps(inventory))
    plan_out = tmp_path / "imported.json"
    assert main(["plan", "import", "--format", "arpa", str(src), "-o", str(plan_out)]) == 0
    plan = load_plan(plan_out)
    assert plan.part("Nut_0").is_removed and not plan.part("Screw_1").is_removed
    back = tmp_path / "back.json"
    assert main(["plan", "export", "--format", "arpa", str(plan_out), "-o", str(back)]) == 0
    out = json.loads(back.read_text())
    assert out.keys() == inventory.keys()
    for k, v in inventory.items():
        assert out[k]["is_removed"] == v["is_removed"]
        assert out[k]["location"] == pytest.approx(v["location"], abs=1e-12)
    # the parts-list layout, of the template's cover fasteners
    tpl = tmp_path / "tpl.json"
    assert main(["plan", "new", "-o", str(tpl)]) == 0
    capsys.readouterr()
    assert (
        main(
            ["plan", "export", "--format", "arpa", str(tpl), "--as", "parts-list", "--step", "s02"]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert len(doc) == 68 and all(len(v) == 3 for v in doc.values())


def test_import_refuses_a_bad_file(tmp_path: Path, capsys) -> None:
    src = tmp_path / "bad.json"
    src.write_text('{"Nut_0": [0, 0, "z"]}')
    assert main(["plan", "import", "--format", "arpa", str(src)]) == 2
    assert "Nut_0[2]" in capsys.readouterr().err
