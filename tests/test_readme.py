"""The README's test command is the one .ci/run runs."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    blocks = [b.split("```", 1)[0].strip() for b in readme.split("```sh\n")[1:]]
    test_cmd = next(b for b in blocks if "pytest" in b)
    assert test_cmd in ci.splitlines()


def test_readme_main_command_runs(tmp_path, monkeypatch):
    """The README's first command (after the install) works and writes a validated file."""
    import shlex

    from typer.testing import CliRunner

    from calib.cli.main import app
    from calib.model.params import load_params

    readme = (ROOT / "README.md").read_text()
    blocks = [b.split("```", 1)[0].strip() for b in readme.split("```sh\n")[1:]]
    main = blocks[0]
    assert "pytest" not in main
    calib_part = main.split("&& calib ", 1)[1]
    args = shlex.split(calib_part)
    monkeypatch.chdir(ROOT)
    out = tmp_path / "new.yaml"
    k = args.index("--out")
    args[k + 1] = str(out)
    report = tmp_path / "report.html"
    if "--report" in args:
        args[args.index("--report") + 1] = str(report)
    result = CliRunner().invoke(app, [*args, "--quiet"])
    assert result.exit_code == 0, result.output
    pf = load_params(out)
    assert pf.calibration["validation"]["passed"] is True
    assert pf.calibration["updated"]  # the worn log changes the Table 1 file
    if "--report" in args:
        assert report.stat().st_size > 10_000 and b"<img" in report.read_bytes()
