"""Mutation testing of dbw_bridge/safety/ with mutmut, on a scratch copy of the checkout.

Every mutant of the safety modules is run against the safety tests (tests/safety, the bridge's
transition and reproduction tests, the docs checks); a mutant that no test kills is a survivor,
each of which docs/safety.md ("Mutation testing") justifies as equivalent or names as a gap.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import shutil
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: The tests each mutant runs (mutmut picks, per mutated function, those that reach it, fastest first, and
#: stops at the first failure): the safety package's own tests, the bridge's transition and reproduction
#: tests and the README checks of the state table.
TESTS = ["tests/safety", "tests/test_bridge.py", "tests/test_bridge_safety.py", "tests/test_docs.py"]
#: Left out: tests/safety/test_safety_docs.py only parses docs/safety.md and test sources; it cannot kill a
#: mutant but cost every surviving one 3 s. (An ignore rather than a file list, so that a new test file
#: in tests/safety is an incremental stats run for mutmut, not a reset of every result.)
IGNORED = ["tests/safety/test_safety_docs.py"]
SETUP_CFG = """[mutmut]
source_paths =
    dbw_bridge
only_mutate =
    dbw_bridge/safety/*
also_copy =
    configs
    dbc
    docs
    README.md
pytest_add_cli_args_test_selection =
{tests}
pytest_add_cli_args =
    -p
    no:cacheprovider
    -q
    -x
{ignored}
"""


def scratch_copy(scratch: Path) -> None:
    """The tracked files of the checkout (as they are in the work tree) in ``scratch``, plus setup.cfg."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.split()
    keep = scratch / "mutants"
    for entry in scratch.iterdir() if scratch.exists() else ():
        if entry != keep:
            shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
    for name in files:
        source = ROOT / name
        if source.is_file():
            target = scratch / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
    tests = "\n".join(f"    {t}" for t in TESTS)
    ignored = "\n".join(f"    --ignore={t}" for t in IGNORED)
    (scratch / "setup.cfg").write_text(SETUP_CFG.format(tests=tests, ignored=ignored))


def pending(scratch: Path, patterns: list[str]) -> list[str]:
    """The mutants of the store in ``scratch`` that have no verdict yet and match one of ``patterns`` (any,
    if none). mutmut re-tests every mutant a pattern names, killed ones too; naming only these resumes a run."""
    names = []
    for meta in sorted((scratch / "mutants" / "dbw_bridge" / "safety").glob("*.py.meta")):
        verdicts = json.loads(meta.read_text())["exit_code_by_key"]
        names += [name for name, code in verdicts.items() if code is None
                  and (not patterns or any(fnmatch.fnmatchcase(name, p) for p in patterns))]
    return names


KILLED = ("killed", "timeout", "segfault")  # a timeout or a crash is a detected mutant too
COLUMNS = ("killed", "survived", "no tests", "timeout", "not checked")


def summary(rows: list[tuple[str, str]]) -> str:
    """Per module and in total: killed / survived / no tests / timeout / not checked, and the score
    killed / (killed + survived) (timeouts count as killed; "no tests" and "not checked" are not judged)."""
    per: dict[str, Counter[str]] = defaultdict(Counter)
    for name, status in rows:
        module = name.split(".")[2] if name.startswith("dbw_bridge.safety.") else name.split(".")[0]
        per[module][status] += 1
        per["total"][status] += 1
    out = [f"{'module':14}" + "".join(f"{c:>13}" for c in COLUMNS) + f"{'score':>9}"]
    for module in [*sorted(m for m in per if m != "total"), "total"]:
        c = per[module]
        killed = sum(c[k] for k in KILLED)
        judged = killed + c["survived"]
        score = f"{100.0 * killed / judged:.1f} %" if judged else "-"
        out.append(f"{module:14}" + "".join(f"{c[k]:>13}" for k in COLUMNS) + f"{score:>9}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scratch", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / f"dbw-mutation-{ROOT.name}")
    parser.add_argument("--max-children", type=int, default=1, help="parallel mutant runs (default: %(default)s)")
    parser.add_argument("--results", action="store_true", help="only print the last run's survivors")
    parser.add_argument("--pending", action="store_true", help="only the mutants (of PATTERN...) that have no "
                        "verdict in the store yet: resume a stopped run without re-testing the killed ones")
    parser.add_argument("patterns", nargs="*", help="only the mutants matching these fnmatch patterns, e.g. "
                        "'dbw_bridge.safety.state_machine*' (default: every mutant of dbw_bridge/safety)")
    args = parser.parse_args(argv)
    scratch = args.scratch
    env = {**os.environ, "PYTHONPATH": str(scratch)}
    if not args.results:
        scratch.mkdir(parents=True, exist_ok=True)
        scratch_copy(scratch)
        names = args.patterns
        if args.pending:
            names = pending(scratch, args.patterns)
            if not names:
                print("tools/mutation: no mutant without a verdict in the store" +
                      ("" if (scratch / "mutants").is_dir() else f" ({scratch}/mutants does not exist: run without --pending)"))
                return 0
            print(f"tools/mutation: {len(names)} mutants without a verdict")
        run = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(args.max_children),
                              *names], cwd=scratch, env=env)
        if run.returncode not in (0, 1):
            return run.returncode
    results = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=scratch, env=env,
                             capture_output=True, text=True)
    lines = [line.strip() for line in results.stdout.splitlines() if ":" in line]
    rows = [(name.strip(), status.strip()) for name, status in (line.rsplit(":", 1) for line in lines)]
    for name, status in rows:
        if status == "survived":
            print(f"survived: {name}")
    print(summary(rows))
    print(f"show one: (cd {scratch} && {sys.executable} -m mutmut show NAME)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
