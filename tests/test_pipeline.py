"""Pipeline files: the shipped ones load; bad ones fail with every problem listed."""

from __future__ import annotations

import jsonschema
import pytest
import yaml

from morpinet_data.core.schema_files import load_schema
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.errors import PipelineError


def test_paper_pipeline_follows_the_publishers_splits(data_root, repo_root):
    p = load_pipeline(repo_root / "pipelines" / "paper.yaml", data_root)
    split = {r.name: r.split for r in p.recordings}
    assert [n for n, s in split.items() if s == "train"] == list("ahjklmnor")
    assert [n for n, s in split.items() if s == "test"] == list("defg")
    assert [n for n, s in split.items() if s == "ins"] == ["b", "c"]
    assert [n for n, s in split.items() if s == "morpi_gain"] == [
        f"morpi_train/{t}" for t in "ajkn"
    ]
    a = next(r for r in p.recordings if r.name == "a")
    assert a.optional and "no IMU files" in (a.missing or "")
    assert "a" not in [r.name for r in p.available()]
    assert "i" not in [r.name for r in p.available()]  # listed as unused
    assert p.windows.stride_for("train") == 1 and p.windows.stride_for("test") == 2
    assert len(p.sha256) == 64


def test_sample_pipeline_needs_no_dataset(repo_root):
    p = load_pipeline(repo_root / "pipelines" / "sample.yaml")
    [g] = p.available()
    assert g.source == "raw" and set(g.raw.imu) == {"4", "5"} and g.raw.rtk.exists()


@pytest.mark.parametrize("name", ["paper", "sample"])
def test_shipped_pipelines_validate_against_the_schema(name, repo_root):
    doc = yaml.safe_load((repo_root / "pipelines" / f"{name}.yaml").read_text())
    jsonschema.validate(doc, load_schema("pipeline"))


def test_every_problem_is_reported_at_once(tmp_path, data_root):
    bad = {
        "name": "bad",
        "colour": "red",
        "recordings": [
            {"name": "h", "source": "published", "split": "training"},
            {"name": "zz", "source": "published", "split": "test"},
            {"name": "h", "source": "published", "split": "train"},
            {
                "name": "x",
                "source": "raw",
                "split": "test",
                "imu": {"1": "nope.csv"},
                "rtk": "nope.nmea",
            },
        ],
        "windows": {"samples": 25},
    }
    (tmp_path / "pipelines").mkdir()
    p = tmp_path / "pipelines" / "bad.yaml"
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(PipelineError) as exc:
        load_pipeline(p, data_root)
    text = str(exc.value)
    for needle in (
        "unknown key 'colour'",
        "unknown split 'training'",
        "'zz': ",
        "listed twice",
        "missing file(s)",
        "windows.samples: found 25, expected 24",
    ):
        assert needle in text, needle
    assert len(exc.value.problems) >= 6
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, load_schema("pipeline"))


def test_not_yaml_is_one_clear_error(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(PipelineError, match="not valid YAML"):
        load_pipeline(p)


def test_section_hashes_ignore_evaluation_edits(tmp_path, repo_root):
    src = (repo_root / "pipelines" / "sample.yaml").read_text()
    (tmp_path / "pipelines").mkdir()
    a, b = tmp_path / "pipelines" / "a.yaml", tmp_path / "pipelines" / "b.yaml"
    a.write_text(src)
    b.write_text(src.replace("lookahead_windows: 1", "lookahead_windows: 0"))
    pa, pb = load_pipeline(a, check_sources=False), load_pipeline(b, check_sources=False)
    assert pa.sha256 != pb.sha256
    assert pa.dataset_sha256 == pb.dataset_sha256 and pa.training_sha256 == pb.training_sha256
    c = tmp_path / "pipelines" / "c.yaml"
    c.write_text(src.replace("max_distance_m: 0.5", "max_distance_m: 0.6"))
    assert load_pipeline(c, check_sources=False).dataset_sha256 != pa.dataset_sha256
