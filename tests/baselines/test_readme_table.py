"""The README's suite table: made from the published reference scores (and kept equal to them),
by the reference scores' own command, with its boundary's errors."""

import json
import os

import pytest

from baselines import reference_scores as refs

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PUBLISHED = os.path.join(ROOT, "docs", "reference_scores.json")
README = os.path.join(ROOT, "README.md")


def _published_results():
    with open(PUBLISHED) as f:
        return json.load(f)["results"]


def _between_markers(text):
    lines = text.split("\n")
    return lines[lines.index(refs.README_BEGIN) + 1 : lines.index(refs.README_END)]


def test_the_readme_suite_table_is_the_published_scores():
    results = _published_results()
    with open(README) as f:
        table = _between_markers(f.read())
    assert table == refs.readme_table(results)  # else: make the table again (the marker line's command)
    assert len(table) == 2 + len(results)


def test_a_row_reads_its_cells_from_the_scores():
    stat = lambda mean, low, high: {"mean": mean, "low": low, "high": high, "n": 500}
    row = {pol: {"success": stat(0.5, 0.45, 0.55), "agents_collided": stat(0.0, 0.0, 0.0)} for pol in ("apf", "pd")}
    row[refs.SHIPPED_MODEL] = {"success": stat(0.994, 0.98, 1.0), "agents_collided": stat(0.012, -0.001, 0.025)}
    row["apf_los"] = {"success": stat(0.0, 0.0, 0.0076), "agents_collided": stat(-0.001, -0.003, 0.001)}
    row["random"] = {"success": stat(0.0, 0.0, 0.0076), "agents_collided": stat(3.0, 3.0, 3.0)}
    header, rule, line = refs.readme_table({"forest": row})
    assert header.startswith("| scenario | APF + PD success | policy success |") and rule.count("---") == 9
    # a value within 0.005 of zero is 0.00, an interval that rounds to one value is left out, and
    # PD only and random never show one
    assert line == (
        "| forest | 0.50 [0.45, 0.55] | 0.99 [0.98, 1.00] | 0.00 | 0.01 [0.00, 0.03] | 0.00 [0.00, 0.01] | 0.00 "
        "| 0.50 | 0.00 |"
    )


def test_the_table_names_a_policy_the_scores_lack():
    results = {"forest": {"apf": {}, "pd": {}}}
    with pytest.raises(ValueError, match=r"needs \['apf_los', 'baselines/models/ppo_apf_residual.zip', 'random'\]"):
        refs.readme_table(results)


def test_table_only_makes_a_readme_table_from_the_scores(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\n{refs.README_BEGIN}\n| stale |\n{refs.README_END}\n\nafter\n")
    assert refs.main(["--table-only", "--readme", str(readme), "--out", PUBLISHED[: -len(".json")]]) == 0
    text = readme.read_text()
    assert _between_markers(text) == refs.readme_table(_published_results())
    assert text.startswith("# title\n\n") and text.endswith("\n\nafter\n") and "stale" not in text
    assert os.listdir(tmp_path) == ["README.md"]  # written atomically
    assert "wrote the suite table of" in capsys.readouterr().out


@pytest.mark.parametrize(
    "text, found",
    [
        ("no markers\n", "found 0 and 0"),
        (f"{refs.README_END}\n{refs.README_BEGIN}\n", "found 1 and 1"),
        (f"{refs.README_BEGIN}\n{refs.README_BEGIN}\n{refs.README_END}\n", "found 2 and 1"),
    ],
)
def test_a_readme_without_its_marker_lines_is_refused_before_any_run(tmp_path, capsys, text, found):
    readme = tmp_path / "README.md"
    readme.write_text(text)
    # the suite on 500 episodes would take minutes: the refusal comes first
    assert refs.main(["--readme", str(readme), "--out", str(tmp_path / "ref"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert f"{readme}: needs the line" in err and found in err
    assert readme.read_text() == text and sorted(os.listdir(tmp_path)) == ["README.md"]


def test_table_only_arguments_are_checked(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text(f"{refs.README_BEGIN}\n{refs.README_END}\n")
    (tmp_path / "empty.json").write_text(json.dumps({"families": {}}))
    cases = [
        (["--table-only"], "--table-only makes the table of --readme PATH, which is not given"),
        (
            ["--table-only", "--readme", str(tmp_path / "nope.md")],
            f"argument --readme: no such file '{tmp_path}/nope.md'",
        ),
        (
            ["--table-only", "--readme", str(readme), "--out", str(tmp_path / "missing")],
            "missing.json, which does not exist",
        ),
        (
            ["--table-only", "--readme", str(readme), "--out", str(tmp_path / "empty")],
            "has no suite scores ('results')",
        ),
        (
            ["--table-only", "--readme", str(readme), "--episodes", "5", "--no-progress"],
            "--table-only runs nothing, so --episodes, --no-progress would have no effect; leave them out",
        ),
        (
            ["--table-only", "--readme", str(readme), "--sections", "suite"],
            "so --sections would have no effect",
        ),
    ]
    for args, match in cases:
        with pytest.raises(SystemExit) as info:
            refs.main(args)
        err = capsys.readouterr().err
        assert info.value.code == 2 and err.count("\n") == 1 and match in err, (args, err)
    assert readme.read_text() == f"{refs.README_BEGIN}\n{refs.README_END}\n"
