"""The public API at the packages' roots: the re-exports, mapping overrides, a built model as the
input of the PEM and Monte Carlo runs, and the README's Python example run as written."""

import importlib
import re
from pathlib import Path

import numpy as np
import pytest

from cases import small
import montecarlo
import pem
import reliability
from pem import pseudo_excitation
from montecarlo import runner

README = Path(__file__).resolve().parents[1] / "README.md"
SMALL = small(16, "analysis.duration=0.6")


@pytest.mark.parametrize("package", [pem, montecarlo, reliability])
def test_every_public_name_is_the_defining_modules_object(package):
    """Each name of ``__all__`` resolves at the root to the object of the module that defines it
    (a re-export, not a copy), and ``dir()`` lists it."""
    assert package.__all__
    for name in package.__all__:
        obj = getattr(package, name)
        assert name in dir(package)
        if name == "__version__":
            assert isinstance(obj, str)
            continue
        home = importlib.import_module(obj.__module__)
        assert getattr(home, name) is obj, name
        assert obj.__module__.startswith(package.__name__ + "."), (name, obj.__module__)


def test_unknown_root_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'run_everything'"):
        pem.run_everything  # noqa: B018


def test_mapping_overrides_equal_the_string_overrides():
    a = pem.load_case("paper", {"train.n_cars": 2, "analysis.speed_kmh": 300.0, "limits.name": "EN 14363"})
    b = pem.load_case("paper", ["train.n_cars=2", "analysis.speed_kmh=300", 'limits.name="EN 14363"'])
    assert a == b and a["train"]["n_cars"] == 2 and a["analysis"]["speed_kmh"] == 300.0
    text = "[train]\nn_cars = 3\n"
    assert pem.loads_case(text, {"analysis.dt": 0.0005})["analysis"]["dt"] == 0.0005


@pytest.mark.parametrize("overrides, message", [
    ({"train.n_car": 2}, r"^train\.n_car = 2: unknown key \(did you mean 'n_cars'\?\)"),
    ({"train": 2}, r"^override 'train': 2: KEY must be TABLE\.KEY"),
    ({"analysis.speed_kmh": "fast"}, r'^analysis\.speed_kmh = "fast": must be a number in \[1, 600\]'),
    ({"train.n_cars": 0}, r"^train\.n_cars = 0: must be an integer in \[1, 32\]"),
])
def test_mapping_override_errors_name_key_value_and_what_is_allowed(overrides, message):
    with pytest.raises(pem.CaseError, match=message) as err:
        pem.load_case("paper", overrides)
    assert "\n" not in str(err.value)


def _refuse_build(case):
    raise AssertionError("the model was built again")


@pytest.mark.slow
def test_run_pem_and_run_mc_take_a_built_model(monkeypatch):
    """A built model is used as given (not built again) and gives the case's bits."""
    case = pem.load_case("paper", SMALL)
    model = pem.build_model(case)
    ref_pem = pem.run_pem(case)
    ref_mc = montecarlo.run_mc(case, n_samples=16, seed=3)
    monkeypatch.setattr(pseudo_excitation, "build_model", _refuse_build)
    monkeypatch.setattr(runner, "build_model", _refuse_build)
    res = pem.run_pem(model)
    mc = montecarlo.run_mc(model, n_samples=16, seed=3)
    assert res.case == case and np.array_equal(res.std, ref_pem.std) and np.array_equal(res.mean, ref_pem.mean)
    assert np.array_equal(mc.mean, ref_mc.mean) and np.array_equal(mc.std, ref_mc.std)
    assert res.std.shape == mc.std.shape == (len(model.outputs.names), model.n_steps + 1)


@pytest.mark.slow
def test_readme_python_example_runs_as_written(capsys):
    """The README's Python example, executed as it stands."""
    text = README.read_text(encoding="utf-8").split("## Python\n", 1)[1]
    block = re.search(r"```python\n(.*?)```", text, flags=re.S).group(1)
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102
    analysis = namespace["analysis"]
    assert isinstance(analysis, reliability.SpeedAnalysis)
    assert analysis.speed_kmh == 300.0 and analysis.case["train"]["n_cars"] == 2
    assert namespace["mc"].n_samples == 32 and len(analysis.exceedance) > 0
    assert "bridge_acc_z_std" in capsys.readouterr().out


def test_library_errors_name_parameters_and_the_cli_its_options(tmp_path):
    case = pem.load_case("paper", SMALL)
    with pytest.raises(pem.case.ParameterError) as err:
        reliability.run_report(case, [250.0], tmp_path / "r", n_samples=1)
    assert str(err.value) == "n_samples = 1: must be >= 2 (standard deviations across samples)"
    assert err.value.for_options({"n_samples": "--samples"}) == \
        "--samples 1: must be >= 2 (standard deviations across samples)"
    with pytest.raises(pem.case.ParameterError, match=r"^speeds_kmh = 250 250: speeds must be distinct$"):
        reliability.run_report(case, [250.0, 250.0], tmp_path / "r")
    with pytest.raises(pem.case.ParameterError, match=r"^speeds_kmh = '1:2': must be START:STOP:STEP"):
        reliability.run_sweep(case, "1:2", tmp_path / "s")
    switch = pem.case.ParameterError([("resume", None), ("n_samples", "3")], "another run")
    assert str(switch) == "resume, n_samples = 3: another run"
    assert switch.for_options({"resume": "--resume"}) == "--resume, n_samples = 3: another run"
    assert isinstance(switch, pem.CaseError)


def test_no_library_error_message_names_a_command_line_option():
    """Messages raised outside the command line (reliability/cli.py, reliability/commands.py) name parameters:
    none starts with an option's "--"."""
    root = Path(__file__).resolve().parents[1]
    allowed = {root / "reliability" / "cli.py", root / "reliability" / "commands.py"}
    pattern = re.compile(r"""(?:Error|raise)\w*\(\s*f?["']--""")
    found = [f"{p.relative_to(root)}:{i}" for pkg in ("pem", "montecarlo", "reliability")
             for p in sorted((root / pkg).glob("*.py")) if p not in allowed
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if pattern.search(line)]
    assert not found, found


@pytest.mark.slow
def test_the_three_results_share_one_base_axis_order_and_files(tmp_path):
    """Deterministic, PEM and MC results: (output, time) arrays, the case and its hash in the
    dataset, save/load to the same values, and a file of one kind refused by another."""
    case = pem.load_case("paper", SMALL)
    model = pem.build_model(case)
    results = {"deterministic": pem.run_deterministic(model), "pem": pem.run_pem(model),
               "mc": montecarlo.run_mc(model, n_samples=16, seed=2)}
    n_out, n_t = len(model.outputs.names), model.n_steps + 1
    arrays = {"deterministic": "values", "pem": "std", "mc": "std"}
    for kind, res in results.items():
        assert isinstance(res, pem.results.Result) and res.kind == kind and res.case == case
        assert getattr(res, arrays[kind]).shape == (n_out, n_t)
        assert res.index("bridge_acc_z") == model.outputs.names.index("bridge_acc_z")
        ds = res.to_dataset()
        assert ds.attrs["case_hash"] == pem.case.case_hash(case) and ds.attrs["result_kind"] == kind
        assert list(res.to_dataframe().columns)[0] == "time"
        path = res.save(tmp_path / f"{kind}.nc")
        back = type(res).load(path)
        assert back.case == case and back.names == res.names
        assert np.array_equal(getattr(back, arrays[kind]), getattr(res, arrays[kind]))
    assert np.array_equal(results["deterministic"].values, results["pem"].mean)
    with pytest.raises(ValueError, match="holds a pem result, not a mc result"):
        montecarlo.MCResult.load(tmp_path / "pem.nc")
