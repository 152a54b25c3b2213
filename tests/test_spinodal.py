"""The cavitation-spinodal warning (issue 23): its table is the committed map, and it warns where the map says."""

import importlib.util
import json
import subprocess
import sys
import warnings
from pathlib import Path

import openmm.unit as unit
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, SpinodalWarning, scene
from openmm_kernelbd.spinodal import SPINODAL_MAP, SPINODAL_MARGIN, spinodal_margin
from openmm_kernelbd.scenes import hdpe_melt

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "docs" / "pressure_curvature"


def _benchmark():
    spec = importlib.util.spec_from_file_location("spinodal_map", ROOT / "benchmarks" / "spinodal_map.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cells_from_runs():
    """The map's cells, derived again from the runs in the committed jsonl by the benchmark's own analysis."""
    bench = _benchmark()
    rows = [json.loads(line) for line in (MAP / "spinodal_map.jsonl").read_text().splitlines()]
    keys = dict.fromkeys(bench.cell_key(r) for r in rows if r["kind"] == "done")
    cells = [bench.summarize([r for r in rows if r["kind"] == "run" and bench.cell_key(r) == key]) for key in keys]
    return [c for c in cells if (c["particles"], c["seed"]) == (1000, 5)]  # the map; other N and seeds check it


def _map_entry(cell):
    """What SPINODAL_MAP should hold for one measured cell (rounded to 4 significant digits)."""
    if cell["root_over_nref"] is None:  # P(n) above 1 atm everywhere: the 1 atm state is past the spinodal
        return 0.0, cell["p_min_nref_kt"], False
    if cell.get("margin") is not None:
        return cell["margin"][0], cell["p_s_nref_kt"][0], False
    # no fit: the density of the lowest pressure, a lower bound where P(n) still fell there
    n_min = cell["n_at_p_min"]
    return (cell["root_over_nref"] - n_min) / cell["root_over_nref"], cell["p_min_nref_kt"], cell["first_cavitated"] is None


def test_the_code_table_is_the_committed_map():
    cells = _cells_from_runs()
    assert len(cells) == len(SPINODAL_MAP)
    table = {(float(f"{row[0]:.4g}"), row[1]): row[2:] for row in SPINODAL_MAP}
    for cell in cells:
        margin, tension, lower_bound = table[(float(f"{cell['kt_r']:.4g}"), cell["nc"])]
        expected = _map_entry(cell)
        assert margin == pytest.approx(expected[0], rel=1e-3, abs=1e-4), cell["scene"]
        assert tension == pytest.approx(expected[1], rel=1e-3, abs=1e-3), cell["scene"]
        assert lower_bound == expected[2], cell["scene"]


def test_the_margin_is_the_table_on_its_grid_and_between_its_values_off_it():
    for kt_r, nc, margin, tension, _ in SPINODAL_MAP:
        assert spinodal_margin(kt_r, nc)[0] == pytest.approx(margin, rel=1e-12)
        assert spinodal_margin(kt_r, nc)[1] == pytest.approx(tension, rel=1e-12)
    kts = sorted({row[0] for row in SPINODAL_MAP})
    table = {(row[0], row[1]): row[2] for row in SPINODAL_MAP}
    middle = (kts[0] * kts[1]) ** 0.5
    values = (table[(kts[0], 64)], table[(kts[1], 64)])
    assert min(values) <= spinodal_margin(middle, 64)[0] <= max(values)


def _build(fluid_scene, nc):
    model = KernelBDModel(fluid_scene.fluid, n_neighbors=nc)
    dynamics = BrownianDynamics(timestep=1e-3 * unit.picosecond, friction=fluid_scene.friction)
    return model.create_simulation(400, dynamics, platform="Reference", backend="customgb")  # box above 2.2 rc


def test_a_stiff_long_kernel_warns_with_its_numbers():
    """W100t at Nc 128: the 1 atm root lies within a few per cent of the spinodal (spinodal_map.md)."""
    margin = spinodal_margin(scene("W100t").fluid.reduced_compressibility, 128)[0]
    assert margin < SPINODAL_MARGIN
    with pytest.warns(SpinodalWarning, match=rf"kt_r = 0.000639 with Nc = 128: .* {100 * margin:.1f} % .*spinodal_map.md"):
        _build(scene("W100t"), 128)


def test_a_soft_fluid_does_not_warn():
    """W1t at Nc 64 (margin 9 %, far outside) and the default scene, the Table 1 melt at Nc 128 (6 %)."""
    assert spinodal_margin(scene("W1t").fluid.reduced_compressibility, 64)[0] > 1.5 * SPINODAL_MARGIN
    assert spinodal_margin(hdpe_melt().fluid.reduced_compressibility, 128)[0] > SPINODAL_MARGIN
    with warnings.catch_warnings():
        warnings.simplefilter("error", SpinodalWarning)
        _build(scene("W1t"), 64)
        _build(hdpe_melt(), 128)


def test_quick_mode_writes_the_map(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "spinodal_map.py"), "--quick", "--out", str(tmp_path)],
                   check=True, capture_output=True)
    rows = [json.loads(line) for line in (tmp_path / "spinodal_map.jsonl").read_text().splitlines()]
    runs = [r for r in rows if r["kind"] == "run"]
    assert len(runs) == 2 and all(r["box_over_rc"] > 2.2 for r in runs)
    assert (tmp_path / "spinodal_map.png").stat().st_size > 0
    assert "| W100t |" in (tmp_path / "spinodal_table.md").read_text()


def test_the_advisor_cautions_inside_the_region_only():
    from openmm_kernelbd.workflows.advisor import spinodal_note

    inside = spinodal_note(scene("W10t").fluid, 64)
    assert len(inside) == 1 and "kt_r = 0.00639, Nc = 64" in inside[0] and "run NPT at the target pressure" in inside[0]
    assert spinodal_note(hdpe_melt().fluid, 128) == []
    assert spinodal_note(scene("PE").fluid, 256) == []  # Sanchez-Lacombe: not mapped, not warned about


def test_the_advice_for_a_stiff_fluid_carries_the_caution():
    from openmm_kernelbd.workflows.advisor import Request, advise

    water = scene("W10t")
    advice = advise(water.fluid, water.friction, Request(density=0.05, compressibility=0.5, diffusion=0.1))
    assert sum("cavitation spinodal" in line for line in advice.lines()) == 1
