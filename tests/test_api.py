"""The public Python API (README "Python API"): the README's example runs as it stands, and the
package exports exactly what the README lists."""

import re
from pathlib import Path

import pytest

import uuv

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.slow
def test_the_readme_example_runs(built_fmu, capsys):
    section = README.read_text().split("## Python API", 1)[1]
    (code,) = re.findall(r"```python\n(.*?)```", section.split("\n## ", 1)[0], re.S)
    exec(compile(code, "README.md", "exec"), {})
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("2.0 ") and printed[1] == "(201, 3)"


def test_the_package_exports_the_documented_api_and_nothing_else():
    assert uuv.__all__ == ["Scenario", "load_scenario", "simulate", "fly", "load_run", "metrics"]
    assert uuv.simulate.__module__ == uuv.fly.__module__ == "uuv.api"
    try:
        uuv.Controller
    except AttributeError as e:
        assert "no attribute 'Controller'" in str(e)
    else:
        raise AssertionError("uuv.Controller should not exist")
