"""Provenance (maglev_gym.provenance): versions, commit, platform, one missing marker."""

from __future__ import annotations

import datetime as dt
import json
import platform
import subprocess
from importlib import metadata

import numpy as np

from maglev_gym import provenance as prov


def test_versions_are_the_installed_ones_and_missing_is_null():
    v = prov.package_versions(("numpy", "no-such-distribution-xyz"))
    assert list(v) == ["python", "numpy", "no-such-distribution-xyz"]
    assert v["python"] == platform.python_version()
    assert v["numpy"] == metadata.version("numpy") == np.__version__
    assert v["no-such-distribution-xyz"] is prov.MISSING is None
    assert json.loads(json.dumps(v))["no-such-distribution-xyz"] is None  # JSON null


def test_git_commit_of_a_checkout_and_outside_one(tmp_path):
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                          cwd=prov._REPO)
    got = prov.git_commit()
    if head.returncode == 0:
        assert got.removesuffix("-dirty") == head.stdout.strip()
    else:
        assert got is prov.MISSING
    assert prov.git_commit(tmp_path) is prov.MISSING  # not a checkout


def test_provenance_record():
    p = prov.provenance(("numpy",))
    assert set(p) == {"date", "git_commit", "versions", "platform"}
    age = dt.datetime.now(dt.UTC) - dt.datetime.fromisoformat(p["date"])
    assert dt.timedelta(0) <= age < dt.timedelta(minutes=1)
    assert p["versions"]["numpy"] == np.__version__
    assert p["platform"]["system"] == platform.platform()
    json.dumps(p)  # JSON-serialisable


def test_versions_are_looked_up_only_here():
    """Datasets, trained models, RL runs and the report record what this module gives: no
    other module of the project asks importlib.metadata for a version."""
    import ast
    from pathlib import Path

    root = Path(prov.__file__).resolve().parents[1]
    users = []
    for top in ("maglev_gym", "baselines", "training", "benchmarks"):
        for path in (root / top).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Attribute) and node.attr == "version" \
                        and isinstance(node.value, (ast.Name, ast.Attribute)) \
                        and getattr(node.value, "id", getattr(node.value, "attr", "")) in (
                            "metadata", "md"):
                    users.append(str(path.relative_to(root)))
    assert sorted(set(users)) == ["maglev_gym/provenance.py"]
