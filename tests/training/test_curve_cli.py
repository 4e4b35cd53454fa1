"""`python -m training.curve` on logs it cannot use: one error line naming the file and the problem."""

import json

from training import curve


def test_curve_bad_logs_are_clear_errors(tmp_path, capsys):
    cases = {
        "missing.csv": None,
        "empty.csv": "iteration,env_steps,wall_s,reward\n",
        "other.csv": "a,b\n1,2\n",
        "text.csv": "iteration,env_steps,wall_s,reward\n1,10,0.5,1.2\n2,20,1.0,x\n",
    }
    expected = {
        "missing.csv": "cannot read the training log",
        "empty.csv": "no iterations logged",
        "other.csv": "not a training.run log (no column iteration, env_steps, wall_s)",
        "text.csv": "row 3, column reward: 'x' is not a number",
    }
    for name, text in cases.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        assert curve.main([str(path), "--out", str(tmp_path / "c.png")]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {path}: ") and expected[name] in err, err
        assert not (tmp_path / "c.png").exists()


def test_curve_summary_of_a_small_log(tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text("iteration,env_steps,wall_s,reward,ep_return\n1,10,0.5,1.0,2.0\n2,20,1.0,3.0,6.0\n")
    assert curve.main([str(log), "--window", "1"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["iterations"] == 2 and out["env_steps"] == 20 and out["reward"] == [1.0, 3.0]
    assert out["ep_return"] == [2.0, 6.0]


def test_curve_plots_the_critic_and_skips_columns_an_older_log_left_empty(tmp_path, capsys):
    """A log whose explained-variance column starts empty (rows written before the column existed): the summary
    gives the value loss and leaves out a column empty in its first window; the plot is written."""
    log = tmp_path / "log.csv"
    log.write_text("iteration,env_steps,wall_s,reward,loss/value,value/explained_variance\n"
                   "1,10,0.5,1.0,4.0,\n2,20,1.0,2.0,8.0,\n3,30,1.5,3.0,16.0,0.5\n")
    assert curve.main([str(log), "--window", "1", "--out", str(tmp_path / "c.png")]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["loss/value"] == [4.0, 16.0] and "value/explained_variance" not in out
    assert (tmp_path / "c.png").stat().st_size > 10_000
    assert curve.main([str(log), "--window", "2"]) == 0  # the first window of the EV column is still all empty
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["loss/value"] == [6.0, 12.0] and "value/explained_variance" not in out
