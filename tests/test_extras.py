"""Every optional dependency a message names is an extra of pyproject.toml, listed in the README with its install
command; a feature whose extra is missing is bad input (exit 2), not a failed run."""

import re
import tomllib

import pytest

from delaylab.core.extras import MissingExtra, require


def extras(root) -> dict:
    return tomllib.loads((root / "pyproject.toml").read_text())["project"]["optional-dependencies"]


def named_in_the_code(root) -> set[str]:
    names = set()
    for path in [*(root / "delaylab").rglob("*.py"), *(root / "cloud_node").rglob("*.py"),
                 *(root / "robot_node").rglob("*.py")]:
        text = path.read_text()
        names |= set(re.findall(r"""require\(\s*["'](\w+)["']""", text))
        names |= set(re.findall(r"delaylab\[(\w+)\]", text))
    return names


def test_every_extra_the_code_names_exists(root):
    named = named_in_the_code(root)
    assert {"ros", "pandas", "dask"} <= named
    assert named <= set(extras(root)), named - set(extras(root))


def test_the_readme_lists_every_user_extra_with_its_install_command(root):
    readme = (root / "README.md").read_text()
    for extra in set(extras(root)) - {"test"}:
        assert f".venv/bin/pip install -e '.[{extra}]'" in readme, extra


def test_a_missing_extra_names_itself_and_how_to_install_it():
    with pytest.raises(MissingExtra) as err:
        require("ros", "writing MCAP", "json", "delaylab_no_such_module")
    assert str(err.value) == ("writing MCAP needs the ros extra (delaylab_no_such_module is not installed): "
                              ".venv/bin/pip install -e '.[ros]' in a clone, or pip install 'delaylab[ros]'")
    assert isinstance(err.value, ImportError)
    require("ros", "nothing", "json")  # installed: nothing raised


def test_a_sweep_on_a_cluster_without_dask_is_exit_2(paper_yaml, tmp_path, capsys, monkeypatch):
    import sys

    from delaylab.cli import main

    monkeypatch.setitem(sys.modules, "distributed", None)
    assert main(["sweep", str(paper_yaml), "--set", "duration_s=0.2", "--set", "metrics.transient_s=0.1",
                 "--grid", "predictor.alpha=4", "--scheduler", "tcp://127.0.0.1:1", "--metrics", "",
                 "--out", str(tmp_path / "s")]) == 2
    assert "needs the dask extra" in capsys.readouterr().err
