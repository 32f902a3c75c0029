"""Mutation testing by hand-written faults: ``make mutants`` (not part of ``make test``).

Each line of ``tests/mutants.txt`` plants one fault (an exact text replacement in one file) in a
temporary copy of the tree and runs the tests that should catch it. A mutant is *killed* when
those tests fail, and *survives* when they pass: a surviving fault is a hole in the tests. The
last line printed is ``N mutants, K killed, S survived``; the exit status is 0 only when every
mutant is killed.

The copy holds the files git knows about (tracked, plus untracked files that are not ignored:
``git ls-files --cached --others --exclude-standard``), nothing else: no ``.venv``, no outputs.
Tests run with ``cwd`` and ``PYTHONPATH`` set to the copy, so the copy's ``synth`` is imported
ahead of the editable install (checked once before the first mutant). Before the first mutant
that uses a given set of pytest arguments, those tests run once on the unmutated copy and must
pass: a mutant is only counted against tests that pass without it.

Usage::

    python tests/mutants.py                 # every mutant
    python tests/mutants.py --only 3,7      # the 3rd and 7th mutant of the list (1-based)
    python tests/mutants.py -k ground_truth # mutants whose line contains the substring
    python tests/mutants.py --list          # print the parsed list, check that each line applies, exit
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIST = Path(__file__).resolve().with_name("mutants.txt")
SEP = " :: "


@dataclass(frozen=True)
class Mutant:
    number: int  # 1-based position in the list
    lineno: int  # line in mutants.txt
    line: str
    path: str
    old: str
    new: str
    pytest_args: tuple[str, ...]


def unescape(text: str) -> str:
    r"""The list's only escapes: ``\n`` is a newline and ``\\`` a backslash (so a fault can
    span lines); every other character is literal."""
    out, i = [], 0
    while i < len(text):
        if text[i] == "\\" and i + 1 < len(text) and text[i + 1] in "n\\":
            out.append("\n" if text[i + 1] == "n" else "\\")
            i += 2
        else:
            out.append(text[i])
            i += 1
    return "".join(out)


def parse_list(path: Path) -> list[Mutant]:
    mutants = []
    for lineno, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split(SEP)
        if len(fields) != 4:
            raise SystemExit(f"{path.name}:{lineno}: expected 4 fields separated by '{SEP.strip()}', got {len(fields)}: {line}")
        file, old, new, args = (f.strip() for f in fields)
        if not old or old == new:
            raise SystemExit(f"{path.name}:{lineno}: the old text must be non-empty and differ from the new text")
        if not args:
            raise SystemExit(f"{path.name}:{lineno}: no pytest arguments (which tests should catch this fault?)")
        mutants.append(Mutant(len(mutants) + 1, lineno, line, file, unescape(old), unescape(new), tuple(shlex.split(args))))
    return mutants


def applies(m: Mutant, root: Path = REPO) -> str | None:
    """None when the mutant's old text occurs exactly once in its file (under ``root``), else why not."""
    target = root / m.path
    if not target.is_file():
        return "no such file"
    count = target.read_text(encoding="utf-8").count(m.old)
    return None if count == 1 else f"the old text occurs {count} times in {m.path}"


def copy_tree(dst: Path) -> int:
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                           capture_output=True, check=True).stdout.decode().split("\0")
    n = 0
    for rel in files:
        src = REPO / rel
        if not rel or not src.is_file():  # deleted in the work tree, or a submodule
            continue
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst / rel)
        n += 1
    return n


def env_for(copy: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SYNTH_TEST_")}
    env["PYTHONPATH"] = str(copy)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def run_pytest(copy: Path, args: tuple[str, ...], timeout_s: float) -> tuple[int | str, float, str]:
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *args]
    t0 = time.perf_counter()
    # its own process group: on a timeout the whole tree goes (pytest and whatever it started)
    proc = subprocess.Popen(cmd, cwd=copy, env=env_for(copy), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        return "timeout", time.perf_counter() - t0, out
    return proc.returncode, time.perf_counter() - t0, out


def check_import_path(copy: Path) -> None:
    r = subprocess.run([sys.executable, "-c", "import synth; print(synth.__file__)"], cwd=copy, env=env_for(copy),
                       capture_output=True, text=True, check=True)
    got = Path(r.stdout.strip()).resolve()
    if copy.resolve() not in got.parents:
        raise SystemExit(f"the copy is not what gets imported: synth comes from {got}, not from {copy}")


def last_lines(text: str, n: int = 6) -> str:
    return "\n".join("      " + ln for ln in text.strip().splitlines()[-n:])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="", help="comma-separated 1-based mutant numbers")
    ap.add_argument("-k", dest="substring", default="", help="only mutants whose line contains this text")
    ap.add_argument("--list", action="store_true", help="print the mutants and exit")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per pytest run (a timeout counts as killed)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy")
    ap.add_argument("-v", "--verbose", action="store_true", help="show the end of pytest's output for killed mutants too")
    ap.add_argument("--file", type=Path, default=LIST, help="the fault list")
    args = ap.parse_args(argv)

    mutants = parse_list(args.file)
    if args.only:
        wanted = {int(x) for x in args.only.split(",") if x.strip()}
        mutants = [m for m in mutants if m.number in wanted]
    if args.substring:
        mutants = [m for m in mutants if args.substring in m.line]
    if args.list:
        bad = 0
        for m in mutants:
            why = applies(m)
            bad += why is not None
            print(f"{m.number:3d} (line {m.lineno}): {m.path}: {m.old!r} -> {m.new!r}; pytest {' '.join(m.pytest_args)}"
                  + (f"\n    DOES NOT APPLY: {why}" if why else ""))
        print(f"{len(mutants)} mutants listed, {len(mutants) - bad} apply, {bad} do not")
        return 0 if bad == 0 else 1

    tmp = Path(tempfile.mkdtemp(prefix="synth-mutants-"))
    copy = tmp / "tree"
    try:
        n_files = copy_tree(copy)
        check_import_path(copy)
        print(f"copy of {n_files} files in {copy}; {len(mutants)} mutants from {args.file}", flush=True)
        baseline: dict[tuple[str, ...], tuple[int | str, str]] = {}
        killed, survived, broken = [], [], []
        t_all = time.perf_counter()
        for k, m in enumerate(mutants, start=1):
            target = copy / m.path
            head = f"[{k}/{len(mutants)}] #{m.number} {m.path}: {m.old.strip()[:60]!r} -> {m.new.strip()[:60]!r}"
            why = applies(m, copy)
            if why is not None:
                broken.append((m, f"does not apply: {why}"))
                print(f"{head}\n    DOES NOT APPLY: {why}", flush=True)
                continue
            original = target.read_text(encoding="utf-8")
            if m.pytest_args not in baseline:
                rc, secs, out = run_pytest(copy, m.pytest_args, args.timeout)
                baseline[m.pytest_args] = (rc, out)
                print(f"    baseline pytest {' '.join(m.pytest_args)}: rc {rc} ({secs:.0f} s)", flush=True)
            base_rc, base_out = baseline[m.pytest_args]
            if base_rc != 0:
                broken.append((m, f"its tests fail without the fault (rc {base_rc})"))
                print(f"{head}\n    NOT RUN: its tests fail on the unmutated tree (rc {base_rc})\n{last_lines(base_out)}", flush=True)
                continue
            target.write_text(original.replace(m.old, m.new), encoding="utf-8")
            try:
                rc, secs, out = run_pytest(copy, m.pytest_args, args.timeout)
            finally:
                target.write_text(original, encoding="utf-8")
            if rc in (1, 2, "timeout"):  # 1: a test failed; 2: collection/import error; or it hung
                killed.append(m)
                how = {1: "killed", 2: "killed (collection error)", "timeout": "killed (timeout)"}[rc]
                print(f"{head}\n    {how} ({secs:.0f} s)", flush=True)
                if args.verbose:
                    print(last_lines(out, 4), flush=True)
            elif rc == 0:
                survived.append(m)
                print(f"{head}\n    SURVIVED ({secs:.0f} s)", flush=True)
            else:  # 3-5: internal error, usage error, nothing collected: the list is wrong
                broken.append((m, f"pytest exit status {rc} (no tests collected or bad arguments)"))
                print(f"{head}\n    ERROR: pytest exit status {rc}\n{last_lines(out)}", flush=True)
        print(f"\n{len(mutants)} mutants in {time.perf_counter() - t_all:.0f} s")
        for m in survived:
            print(f"SURVIVED  {args.file.name}:{m.lineno}: {m.line}")
        for m, why in broken:
            print(f"LIST ERROR {args.file.name}:{m.lineno} ({why}): {m.line}")
        if broken:
            print(f"({len(broken)} of the survivors below did not apply or could not run: fix the list)")
        s = len(survived) + len(broken)
        print(f"{len(mutants)} mutants, {len(killed)} killed, {s} survived")
        return 0 if s == 0 else 1
    finally:
        if args.keep:
            print(f"kept {copy}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
