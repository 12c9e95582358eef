"""The README's test command is the one .ci/run runs."""

import re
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


# ------------------------------------------------------- the README and docs/ vs the CLI


def _code_blocks(text: str) -> list[str]:
    """The fenced blocks of a markdown page (any language)."""
    return re.findall(r"^```[a-z]*\n(.*?)^```", text, re.M | re.S)


def _commands_quoted() -> list[tuple[str, list[str], list[str]]]:
    """(page, command words, --flags) of every ``calib ...`` line in a code block of the
    README and docs/, with its indented continuation lines (synopses span several)."""
    out = []
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for block in _code_blocks(page.read_text(encoding="utf-8")):
            lines = block.splitlines()
            for i, line in enumerate(lines):
                found = re.match(r"(?:.*&& )?calib ((?:[a-z]+ ?)+)", line)
                if not found or line.startswith((" ", "#")):
                    continue
                words = found.group(1).split()
                text = line
                for more in lines[i + 1 :]:
                    if not more.startswith(" "):
                        break
                    text += " " + more
                out.append((page.name, words, re.findall(r"(?<![\w-])--[a-z][a-z-]*", text)))
    return out


def _cli() -> dict[str, set[str]]:
    """Every command path of the ``calib`` app and its options."""
    import typer

    from calib.cli.main import app

    found: dict[str, set[str]] = {}

    def walk(cmd, path: str) -> None:
        found[path] = {o for p in cmd.params for o in [*p.opts, *p.secondary_opts]}
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, f"{path} {name}".strip())

    walk(typer.main.get_command(app), "")
    return found


def test_commands_and_flags_quoted_in_the_docs_exist():
    """Each ``calib`` command line in the README's and docs/' code blocks names a real
    command, and each of its ``--flags`` is one that command takes (``--help``)."""
    cli = _cli()
    quoted = _commands_quoted()
    assert len(quoted) > 25
    wrong = []
    for page, words, flags in quoted:
        path = ""
        for w in words:
            if f"{path} {w}".strip() not in cli:
                break
            path = f"{path} {w}".strip()
        if path == "" and words[0] != "--version" and not flags == ["--version"]:
            wrong.append(f"{page}: calib {' '.join(words)}: no such command")
            continue
        allowed = cli[path] | {"--help"}
        wrong += [f"{page}: calib {path} {f}" for f in flags if f not in allowed]
    assert wrong == []


def test_readme_lists_every_command_once_with_an_example():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    cli = _cli()
    leaves = {p for p in cli if p and not any(q.startswith(p + " ") for q in cli)}
    rows = re.findall(r"^\| (`.+?`) \|", readme, re.M)
    listed = {c for row in rows for c in re.findall(r"`([a-z ]+)`", row)}
    assert leaves <= listed, sorted(leaves - listed)
    examples = {" ".join(w) for page, w, _ in _commands_quoted() if page == "README.md"}
    missing = [c for c in leaves if not any(e == c or e.startswith(c + " ") for e in examples)]
    assert missing == []


def test_readme_exit_codes_are_the_code_s():
    """The README's exit-code table has one row per code of ``calib.exitcodes``."""
    from calib import exitcodes

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    head = readme.index("## Exit codes")
    rows = re.findall(r"^\| (\d) \|", readme[head : readme.index("\n## ", head + 1)], re.M)
    codes = {v for k, v in vars(exitcodes).items() if k.startswith("EXIT_")}
    assert sorted(int(r) for r in rows) == sorted(codes)


def test_readme_keeps_the_dependency_table():
    """Each runtime dependency of pyproject.toml is justified in the README's table."""
    import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    names = {re.split(r"[\[<>=~!; ]", d, maxsplit=1)[0].lower() for d in meta["dependencies"]}
    readme = (ROOT / "README.md").read_text(encoding="utf-8").lower()
    table = readme[readme.index("## dependencies") : readme.index("## documentation")]
    assert sorted(n for n in names if n not in table) == []
