"""Irregular contact wires: the random line's statistics, a measured file at the droppers, and the
TCUD shape meeting every target; lines that cannot be built name every dropper."""
import json

import numpy as np
import pytest

from oclwarp.cli import main
from oclwarp.irregularity import combine, from_csv, given_the_others, random_line, random_lines
from oclwarp.mesh import build_mesh
from oclwarp.errors import InputFileError, ModelError, OptionError
from oclwarp.model import Defect, load_model
from oclwarp.tcud import ShapeError, solve_shape


def dz_at_droppers(c, defects):
    line = {(d.span, d.dropper): d.dz_m for d in defects}
    return np.array([line.get((s, k), 0.0) for s in range(1, c.spans + 1)
                     for k in range(1, len(c.dropper_positions_m) + 1)])


def test_random_line_has_its_std_and_correlation_and_is_seeded():
    """Over 400 lines the variance at every dropper is STD^2 and neighbours one dropper interval
    apart correlate as exp(-dx / L) (within the sampling error); the same seed, the same line."""
    c = load_model("seed18").catenary
    lines = np.stack([dz_at_droppers(c, ds) for ds in random_lines(c, 0.005, 20.0, seed=4, n=400)])
    assert np.sqrt(np.mean(lines ** 2)) == pytest.approx(0.005, rel=0.05)
    x = np.array([c.dropper_x(s, k) for s in range(1, c.spans + 1) for k in range(1, 10)])
    i, j = 40, 41
    rho = np.mean(lines[:, i] * lines[:, j]) / np.sqrt(np.mean(lines[:, i] ** 2) * np.mean(lines[:, j] ** 2))
    assert rho == pytest.approx(np.exp(-(x[j] - x[i]) / 20.0), abs=0.06)
    assert random_line(c, 0.005, 20.0, 7) == random_line(c, 0.005, 20.0, 7) != random_line(c, 0.005, 20.0, 8)
    with pytest.raises(ModelError, match="irregularity std 60 mm is out of range"):
        random_line(c, 0.06, 20.0, 0)


def test_measured_file_is_taken_at_every_dropper(tmp_path):
    c = load_model("en50318", 4).catenary
    path = tmp_path / "heights.csv"
    path.write_text("x_m,dz_mm\n0,0\n100,-4\n220,2\n")
    got = dz_at_droppers(c, from_csv(path, c))
    x = np.array([c.dropper_x(s, k) for s in range(1, 5) for k in range(1, 10)])
    assert got == pytest.approx(np.interp(x, [0, 100, 220], [0, -4e-3, 2e-3]), abs=1e-12)
    path.write_text("x_m,dz_mm\n0,0\n100,-4\n")
    with pytest.raises(InputFileError, match=r"covers 0 \.\. 100 m; \d+ dropper\(s\) lie outside"):
        from_csv(path, c)


def test_shape_of_an_irregular_line_meets_every_target():
    """TCUD puts the contact wire at design + dz at every dropper (its constraint), and a
    --defect adds to the line's dz at its dropper."""
    m = load_model("en50318", 4)
    mesh = build_mesh(m.catenary)
    line = random_line(m.catenary, 0.004, 30.0, 2)
    healthy, shape = solve_shape(m, mesh=mesh), solve_shape(m, line, mesh=mesh)
    for d in line:
        node = mesh.dropper_nodes[mesh.dropper_element(d.span, d.dropper), 0]
        assert shape.X[node, 2] - healthy.X[node, 2] == pytest.approx(d.dz_m, abs=1e-9)
    both = combine(line, (Defect(2, 5, -0.003),))
    assert dict(((d.span, d.dropper), d.dz_m) for d in both)[(2, 5)] == pytest.approx(
        dict(((d.span, d.dropper), d.dz_m) for d in line).get((2, 5), 0.0) - 0.003)


def test_a_line_that_cannot_be_built_names_every_pushing_dropper():
    m = load_model("en50318", 4)
    with pytest.raises(ShapeError) as exc:
        solve_shape(m, random_line(m.catenary, 0.03, 5.0, 1))
    text = str(exc.value)
    n = int(text.split(" dropper(s) affected in all")[0].split()[-1])
    assert n >= 2 and text.count(" m (") == n  # every one with its position and tension


def test_cli_shape_takes_an_irregularity(capsys):
    assert main(["shape", "--spans", "4", "--irregularity", "random:3:20", "--seed", "5", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    healthy = main(["shape", "--spans", "4", "--json"])
    base = json.loads(capsys.readouterr().out)
    assert healthy == 0 and rep["droppers"] != base["droppers"]
    assert main(["shape", "--spans", "4", "--irregularity", "random:3"]) == 2
    assert "expected random:STD_MM:CORR_M" in capsys.readouterr().err


def test_a_dropper_given_the_others_is_the_markov_closed_form():
    """Equally spaced droppers of an exponentially correlated line: the conditional mean at an
    interior dropper is rho (z[i-1] + z[i+1]) / (1 + rho^2) and its deviation
    std sqrt((1 - rho^2) / (1 + rho^2)); at an end, rho z[1] and std sqrt(1 - rho^2)."""
    std, corr, h = 1.5e-3, 20.0, 5.75
    x = h * np.arange(12)
    z = np.random.default_rng(3).normal(0.0, std, x.size)
    mean, sd = given_the_others(x, z, std, corr)
    rho = np.exp(-h / corr)
    assert np.allclose(mean[1:-1], rho * (z[:-2] + z[2:]) / (1 + rho ** 2), rtol=1e-9, atol=1e-12)
    assert np.allclose(sd[1:-1], std * np.sqrt((1 - rho ** 2) / (1 + rho ** 2)), rtol=1e-9)
    assert np.isclose(mean[0], rho * z[1], rtol=1e-9) and np.isclose(sd[0], std * np.sqrt(1 - rho ** 2), rtol=1e-9)
    with pytest.raises(OptionError, match="std_m"):
        given_the_others(x, z, 0.0, corr)
