"""A model whose drift is not observable has no flat input, yet NMPC and the
baselines, which need none, run on it (issue 25): a field-controlled DC motor
with constant armature voltage, y = speed, u = the field. Its drift
(V - R i)/L, -B w/J leaves i out of every derivative of w."""

import pytest

import flatinput as fi
from flatinput.cli import main

MOTOR = dict(states=["i", "w"], input="u", output="w",
             dynamics=["(V - R*i - K*u*w)/L", "(K*u*i - B*w)/J"],
             parameters={"R": 1.0, "L": 0.1, "K": 0.5, "J": 0.05, "B": 0.01, "V": 10.0},
             domain=["i > -50", "i < 50", "w > -100", "w < 100"], name="bilinear motor")
RUN = dict(t_final=5.0, dt=0.05, h=0.005, poles=[-4, -4])


@pytest.fixture(scope="module")
def motor():
    return fi.System(**MOTOR)


def test_the_design_refuses_and_names_the_controllers_that_need_none(motor, tmp_path):
    with pytest.raises(fi.UnobservableError, match=r"no flat input exists.*NMPC and the "
                                                   r"baselines need none"):
        fi.design(motor)
    d = fi.design(motor, require_flat_input=False)
    assert "no flat input exists" in d.flat_input_problem
    assert d.derive() is d and d.relative_degree == 1
    # what needs the flat input says so, and writes nothing
    for needs in (d.to_latex, d.to_dict, lambda: d.flat_input_vector_field,
                  lambda: d.io_flat, lambda: fi.export_c(d, tmp_path / "c")):
        with pytest.raises(fi.DesignError, match="no flat input exists.*needs a flat input"):
            needs()
    assert not (tmp_path / "c").exists()
    again = d.recipe.build()                      # (what a sweep's workers rebuild)
    assert again.flat_input_problem == d.flat_input_problem
    pendulum = fi.load_model("pendulum")
    assert fi.design(pendulum).flat_input_problem is None
    # where a flat input exists, not requiring one is the same design (its kernels too)
    assert (fi.design(pendulum, require_flat_input=False).recipe.fingerprint()
            == fi.design(pendulum).recipe.fingerprint())


def test_nmpc_tracks_where_the_flat_input_laws_are_refused(motor):
    run = fi.simulate(motor, "5", [0.0, 0.0], controller="nmpc", **RUN)
    assert run.status == "ok" and run.tracked and run.warnings == []
    with pytest.raises(fi.UnobservableError):
        fi.simulate(motor, "5", [0.0, 0.0], **RUN)          # the default law, from the system
    d = fi.design(motor, require_flat_input=False)
    with pytest.raises(fi.DesignError, match=r"default controller \(auto: sampled, "
                                             r"predictive or feedback\) needs a flat input; "
                                             "these do not: .*nmpc"):
        fi.simulate(d, "5", [0.0, 0.0], **RUN)
    linear = fi.simulate(d, "5", [0.0, 0.0], controller="linear", **RUN)
    assert linear.status == "ok"                 # (it runs; tracking is its own matter)


def test_a_baseline_sweeps_a_model_without_a_flat_input(motor):
    table = fi.sweep(motor, "c", ["0", "0"], values={"c": [2.0, 5.0]}, controller="linear",
                     **RUN)
    assert list(table["status"]) == ["ok", "ok"]
    with pytest.raises(fi.UnobservableError):
        fi.sweep(motor, "c", ["0", "0"], values={"c": [2.0, 5.0]}, **RUN)


def test_the_command_line_runs_nmpc_on_it(tmp_path, capsys):
    import yaml
    model = tmp_path / "motor.yaml"
    model.write_text(yaml.safe_dump({**MOTOR, "dynamics": dict(zip(MOTOR["states"],
                                                                   MOTOR["dynamics"]))}))
    options = ["--reference", "5", "--x0", "0,0", "--t-final", "5", "--dt", "0.05",
               "--h", "0.005", "--poles=-4,-4"]
    assert main(["simulate", str(model), "--controller", "nmpc", *options]) == 0
    assert "tracked: yes" in capsys.readouterr().out
    assert main(["simulate", str(model), *options]) == 2
    assert "NMPC and the baselines need none" in capsys.readouterr().err
