#!/usr/bin/env python3
"""Runs every shell block of README.md, docs/*.md and deploy/*/README.md as written.

Usage: scripts/check_docs.py --bin-dir DIR [--list] [--keep] [FILE ...]

Every fenced block tagged ``sh`` (or ``bash``/``shell``) runs, unless the nearest non-blank line
above its fence is a skip marker with its reason:

    <!-- check-docs: skip: a cluster -->

The blocks of one file run in order, in one bash shell (so `&` jobs, `cd` and variables carry
from block to block as for a reader following the page), with `set -e`: the first command that
fails fails its block, named by file and line. Each file runs in its own scratch copy of the
repository (tracked and untracked, not ignored, files), so nothing a block writes lands in the
working tree. What the checks bound, and how:

- sizes: PEGMARL_MAX_STEPS and PEGMARL_MAX_EPISODES (pegmarl_core::config::shorten) cap every
  training budget and episode count, so a documented `--steps 200000` runs a few iterations;
- builds: `cargo build|run [--release] -p PKG` goes to a shim that checks PKG is a package of
  the workspace with that binary and uses the binary the test command already built (a release
  build would add minutes to CI for the same source); any other cargo command fails the block;
- PATH: README.md starts without `pegmarl` on PATH (its quick start puts it there); every other
  page starts where the quick start leaves a reader, `target/release` on PATH;
- processes: a block's `&` job that exits non-zero fails the block that started it, at once
  (not when the block ends: a block may be waiting for what the job would write); jobs still
  running at the end of the file (a service, actors of a run started by hand) are stopped, and
  the whole process group is killed after the file, so no process outlives the check.

After the blocks, facts that code can check are compared with the program's own output
(FACTS below), and the quick-start run's TensorBoard scalars are read back with TensorBoard
itself and compared with its metrics.csv (scripts/check_tensorboard.py, when --venv is given).
"""

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHELL_TAGS = {"sh", "bash", "shell"}
SKIP = re.compile(r"^<!--\s*check-docs:\s*skip:\s*(?P<reason>.*?)\s*-->$")
FENCE = re.compile(r"^(?P<indent>\s*)```(?P<tag>[A-Za-z0-9_+-]*)\s*$")
MAX_STEPS = "20000"
MAX_EPISODES = "10"
FILE_TIMEOUT_S = 900
# A block that would change the machine (root, system directories) never runs, even where the
# check runs as root: it must carry a skip marker.
SYSTEM_CHANGE = re.compile(r"\b(sudo|su|useradd|userdel|groupadd|systemctl|apt-get|apt|dnf)\s"
                           r"|(^|\s|>)/(usr|etc|var|opt|lib|bin|sbin|boot|root)(/|\s|$)", re.M)

# (page, text the page states, command, regex its output must match): a documented default or
# figure that the program itself reports.
FACTS = [
    ("README.md", "played for exactly 100 episodes",
     ["pegmarl", "eval", "--help"], r"--episodes <EPISODES>.*?\[default: 100\]"),
    ("docs/DEMONSTRATIONS.md", "of the run's own team, default 200",
     ["pegmarl", "demos", "collect", "--help"],
     r"--target-eval-episodes <TARGET_EVAL_EPISODES>[^\[]*\[default: 200\]"),
    ("docs/TRANSPORT.md", "483,456 values (1,933,928 bytes with\nthe 104-byte header)",
     ["pegmarl", "bench", "transport", "--json", "--seconds", "0.2"],
     r'"chunk_bytes":1933928(\.0)?[,}]'),
    ("README.md", "`PEGMARL_MAX_STEPS=N` caps every run's training budget",
     ["pegmarl", "train", "--help"], r"PEGMARL_MAX_STEPS"),
]


@dataclass
class Block:
    page: str
    line: int  # the line of the opening fence, 1-based
    text: str
    skip: str | None  # the reason, when skipped


def parse_blocks(page: str, text: str) -> list[Block]:
    """The shell blocks of a Markdown page, with the skip reason of each marked one."""
    blocks, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, tag, indent = i, m.group("tag").lower(), len(m.group("indent"))
        j = i + 1
        while j < len(lines) and not re.match(r"^\s*```\s*$", lines[j]):
            j += 1
        if j == len(lines):
            raise SystemExit(f"{page}:{start + 1}: code fence never closed")
        if tag in SHELL_TAGS:
            body = "\n".join(line[indent:] for line in lines[start + 1:j])
            k = start - 1
            while k >= 0 and not lines[k].strip():
                k -= 1
            skip = None
            if k >= 0 and "check-docs" in lines[k]:
                sm = SKIP.match(lines[k].strip())
                if not sm or not sm.group("reason"):
                    raise SystemExit(f"{page}:{k + 1}: a check-docs marker must read "
                                     "'<!-- check-docs: skip: REASON -->' with a reason")
                skip = sm.group("reason")
            if skip is None and SYSTEM_CHANGE.search(body):
                raise SystemExit(f"{page}:{start + 1}: this block changes the machine (root or a "
                                 "system directory); mark it '<!-- check-docs: skip: root … -->'")
            blocks.append(Block(page, start + 1, body, skip))
        i = j + 1
    return blocks


def pages(selected: list[str]) -> list[str]:
    if selected:
        return selected
    found = ["README.md"] + sorted(str(p.relative_to(ROOT)) for p in ROOT.glob("docs/*.md"))
    found += sorted(str(p.relative_to(ROOT)) for p in ROOT.glob("deploy/*/README.md"))
    return found


def workspace_binaries() -> dict[str, list[str]]:
    """Package name → its binary targets, from cargo metadata."""
    out = subprocess.run(["cargo", "metadata", "--format-version", "1", "--no-deps"],
                         cwd=ROOT, check=True, capture_output=True, text=True).stdout
    return {p["name"]: [t["name"] for t in p["targets"] if "bin" in t["kind"]]
            for p in json.loads(out)["packages"]}


CARGO_SHIM = r'''#!/usr/bin/env bash
# check_docs' cargo: `cargo build|run [--release] -p PKG [-- ARGS]` with the binaries the test
# command built (see scripts/check_docs.py); anything else fails the block.
set -euo pipefail
sub="${1:-}"; shift || true
pkg=""; profile="debug"; args=()
while (($#)); do
    case "$1" in
        --release) profile="release" ;;
        -p|--package) pkg="$2"; shift ;;
        --locked|--quiet|-q) ;;
        --) shift; args=("$@"); break ;;
        *) echo "check_docs cargo shim: unsupported argument '$1' in 'cargo $sub'" >&2; exit 2 ;;
    esac
    shift
done
case "$sub" in build|run) ;; *) echo "check_docs cargo shim: 'cargo $sub' is not run by the docs check" >&2; exit 2 ;; esac
[[ -n "$pkg" ]] || { echo "check_docs cargo shim: 'cargo $sub' without -p PKG" >&2; exit 2; }
bins="$(python3 -c 'import json,sys; print(" ".join(json.load(open(sys.argv[1])).get(sys.argv[2], ["-"])))' "$CHECK_DOCS_PACKAGES" "$pkg")"
[[ "$bins" != "-" ]] || { echo "check_docs cargo shim: no package '$pkg' in the workspace" >&2; exit 101; }
mkdir -p "target/$profile"
for b in $bins; do ln -sf "$CHECK_DOCS_BIN_DIR/$b" "target/$profile/$b"; done
if [[ "$sub" == run ]]; then
    set -- $bins
    (($# == 1)) || { echo "check_docs cargo shim: package '$pkg' has $# binaries" >&2; exit 2; }
    exec "target/$profile/$1" "${args[@]}"
fi
'''

DRIVER_HEAD = r'''set -eE -o pipefail
__status="$CHECK_DOCS_STATUS"
__block=""
declare -A __job_block=()
trap 'echo "fail $__block ${BASH_SOURCE[0]##*/}:$LINENO exit $?: $BASH_COMMAND" >> "$__status"' ERR
__jobs_of() {
    local p
    for p in $(jobs -p); do [[ -n "${__job_block[$p]:-}" ]] || __job_block[$p]="$1"; done
}
# A background job that exits non-zero fails the page at once, while a block still runs: a
# block waiting for what that job would have written (`until [ -s addr ]`) would otherwise
# wait until the page's timeout. `jobs -l` is a builtin (no child, so no recursion). A job
# killed by a signal is not in it (bash drops it from the table at once); the end of the
# page reports that one, from its `wait` status.
__jobs_file="$__status.jobs"
__watch_jobs() {
    jobs -l > "$__jobs_file"
    local line
    while IFS= read -r line; do
        if [[ "$line" =~ ^\[[0-9]+\][+-]?\ +([0-9]+)\ +Exit\ ([0-9]+)\ +(.*)$ ]]; then
            local pid="${BASH_REMATCH[1]}"
            echo "fail ${__job_block[$pid]:-$__block} a background job exited ${BASH_REMATCH[2]}: ${BASH_REMATCH[3]:0:120}" >> "$__status"
            exit 1
        fi
    done < "$__jobs_file"
}
trap __watch_jobs CHLD
'''

DRIVER_TAIL = r'''
__block=""
trap - ERR CHLD
set +e
for p in "${!__job_block[@]}"; do
    # A job that has exited but is not yet reaped (a zombie) is an exited job.
    if kill -0 "$p" 2>/dev/null && [[ "$(ps -o stat= -p "$p" 2>/dev/null)" != Z* ]]; then
        echo "stopped ${__job_block[$p]} $(tr '\0' ' ' < /proc/$p/cmdline 2>/dev/null | cut -c1-120)" >> "$__status"
        kill -TERM "$p" 2>/dev/null
    else
        wait "$p"; rc=$?
        ((rc == 0)) || echo "fail ${__job_block[$p]} a background job exited $rc" >> "$__status"
    fi
done
wait
echo "end" >> "$__status"
'''


def scratch_copy(dest: Path) -> None:
    """The repository's tracked and untracked (not ignored) files under `dest`."""
    names = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                            "--exclude-standard"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for name in filter(None, names):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def run_page(page: str, blocks: list[Block], bin_dir: Path, scratch: Path,
             packages: Path, verbose: bool = True) -> tuple[list[str], float]:
    """Runs a page's blocks; returns its failures and the seconds it took."""
    work = scratch / re.sub(r"[^A-Za-z0-9]+", "-", page)
    work.mkdir(parents=True)
    scratch_copy(work)
    shim = scratch / "shim"
    shim.mkdir(exist_ok=True)
    (shim / "cargo").write_text(CARGO_SHIM)
    (shim / "cargo").chmod(0o755)
    runnable = [b for b in blocks if b.skip is None]
    driver = [DRIVER_HEAD]
    for b in runnable:
        name = f".check-docs-block-{b.line}.sh"
        (work / name).write_text(b.text + "\n")
        driver.append(f'__block="{page}:{b.line}"; echo "start $__block $EPOCHREALTIME" >> "$__status"\n'
                      f'source "{work / name}"\n__jobs_of "$__block"\n'
                      f'echo "ok $__block $EPOCHREALTIME" >> "$__status"\n')
    driver.append(DRIVER_TAIL)
    (work / ".check-docs-driver.sh").write_text("".join(driver))
    status = work / ".check-docs-status"
    env = dict(os.environ)
    path = [str(shim)]
    if page != "README.md":  # where the README's quick start leaves a reader
        (work / "target" / "release").mkdir(parents=True, exist_ok=True)
        for b in sorted(bin_dir.iterdir()):
            if b.name.startswith("pegmarl") and os.access(b, os.X_OK) and b.is_file():
                (work / "target" / "release" / b.name).symlink_to(b)
        path.append(str(work / "target" / "release"))
    env.update({
        "PATH": os.pathsep.join(path + [env["PATH"]]),
        "PEGMARL_MAX_STEPS": MAX_STEPS,
        "PEGMARL_MAX_EPISODES": MAX_EPISODES,
        "CHECK_DOCS_STATUS": str(status),
        "CHECK_DOCS_BIN_DIR": str(bin_dir),
        "CHECK_DOCS_PACKAGES": str(packages),
        "NO_COLOR": "1",
    })
    for var in ("CARGO_TARGET_DIR", "RUST_BACKTRACE", "RUST_LIB_BACKTRACE"):
        env.pop(var, None)
    log = work.with_suffix(".log")
    started = time.monotonic()
    with open(log, "w") as out:
        proc = subprocess.Popen(["bash", ".check-docs-driver.sh"], cwd=work, env=env,
                                stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            proc.wait(timeout=FILE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pass
        timed_out = proc.poll() is None
        kill_group(proc)
    took = time.monotonic() - started
    lines = status.read_text().splitlines() if status.exists() else []
    failures = [line[5:] for line in lines if line.startswith("fail ")]
    started_at = {}
    for line in lines:
        word, *rest = line.split(" ")
        if word == "start":
            started_at[rest[0]] = float(rest[1])
        elif word == "ok" and verbose:
            print(f"  ok {rest[0]} in {float(rest[1]) - started_at[rest[0]]:.1f} s")
        elif word == "stopped" and verbose:
            print(f"  {line}")
    if timed_out:
        failures.append(f"{page}: timed out after {FILE_TIMEOUT_S} s "
                        f"(last: {lines[-1] if lines else 'nothing'})")
    elif "end" not in lines and not failures:
        failures.append(f"{page}: the shell ended early ({lines[-1] if lines else 'no block'})")
    if failures:
        tail = log.read_text(errors="replace").splitlines()[-25:]
        failures[-1] += "\n    " + "\n    ".join(tail)
    return failures, took


def kill_group(proc: subprocess.Popen) -> None:
    """Stops every process the page's shell left, then kills what is left after 5 s."""
    for sig, grace in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 0.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline:
            proc.poll()  # reap the shell: a zombie leader would keep the group alive
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.05)


def check_facts(bin_dir: Path) -> list[str]:
    failures = []
    for page, stated, cmd, expected in FACTS:
        text = (ROOT / page).read_text()
        if stated not in text:
            failures.append(f"fact: {page} no longer says {stated!r} (update FACTS)")
            continue
        out = subprocess.run([str(bin_dir / cmd[0])] + cmd[1:], capture_output=True,
                             text=True).stdout
        if not re.search(expected, out, re.S):
            failures.append(f"fact: {page} says {stated!r} but `{' '.join(cmd)}` "
                            f"does not print {expected!r}")
    return failures


def self_test(bin_dir: Path, packages: Path) -> list[str]:
    """The checker on pages made to fail: it must name the failing block and line, the block
    whose background job failed (also while the block still waits on it), a hung block (by
    timeout) and an unmarked root block."""
    global FILE_TIMEOUT_S
    problems = []
    with tempfile.TemporaryDirectory(prefix="check-docs-self-") as tmp:
        tmp = Path(tmp)
        cases = {
            "fails.md": ("```sh\ntrue\n```\n\ntext\n\n```sh\necho one\nfalse\necho never\n```\n",
                         r"fails\.md:7 \.check-docs-block-7\.sh:2 exit 1: false"),
            "job.md": ("```sh\nsh -c 'exit 3' &\n```\n\n```sh\nsleep 0.2\n```\n",
                       r"job\.md:1 a background job exited 3"),
            "hangs.md": ("```sh\nsleep 60\n```\n", r"hangs\.md: timed out"),
            # A block waiting for a file its failed job never writes fails at once, not at the
            # page's timeout (3 s here).
            "waits.md": ("```sh\nsh -c 'exit 4' &\nuntil [ -s never ]; do sleep 0.1; done\n```\n",
                         r"waits\.md:1 a background job exited 4"),
        }
        saved, FILE_TIMEOUT_S = FILE_TIMEOUT_S, 3
        try:
            for name, (text, want) in cases.items():
                page = tmp / name
                page.write_text(text)
                failures, _ = run_page(str(page), parse_blocks(str(page), text), bin_dir,
                                       tmp / ("scratch-" + name), packages, verbose=False)
                if not any(re.search(want, f.replace(str(page), name)) for f in failures):
                    problems.append(f"self-test {name}: wanted /{want}/, got {failures}")
        finally:
            FILE_TIMEOUT_S = saved
        try:
            parse_blocks("root.md", "```sh\nsudo make install\n```\n")
            problems.append("self-test root.md: an unmarked sudo block was accepted")
        except SystemExit as e:
            if "changes the machine" not in str(e):
                problems.append(f"self-test root.md: {e}")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin-dir", type=Path, required=True,
                    help="directory of the built pegmarl binaries")
    ap.add_argument("--venv", type=Path, help="Python venv with tensorboard (quick-start check)")
    ap.add_argument("--list", action="store_true", help="list the blocks, run nothing")
    ap.add_argument("--keep", action="store_true", help="keep the scratch copies")
    ap.add_argument("pages", nargs="*", help="pages to check (default: all)")
    args = ap.parse_args()
    bin_dir = args.bin_dir.resolve()
    all_blocks = {p: parse_blocks(p, (ROOT / p).read_text()) for p in pages(args.pages)}
    skipped = [b for bs in all_blocks.values() for b in bs if b.skip is not None]
    runnable = sum(1 for bs in all_blocks.values() for b in bs if b.skip is None)
    if args.list:
        for bs in all_blocks.values():
            for b in bs:
                print(f"{b.page}:{b.line}: " + (f"skip ({b.skip})" if b.skip else "run"))
        return 0
    scratch = Path(tempfile.mkdtemp(prefix="check-docs-"))
    packages = scratch / "packages.json"
    packages.write_text(json.dumps(workspace_binaries()))
    failures = self_test(bin_dir, packages)
    print(f"check_docs: self-test {'FAIL' if failures else 'ok'} (a failing block, a failing "
          "background job, one while a block waits on it, a hung page and an unmarked root block are "
          "each reported)")
    try:
        for page, blocks in all_blocks.items():
            if not any(b.skip is None for b in blocks):
                continue
            n = sum(1 for b in blocks if b.skip is None)
            print(f"check_docs: {page}: {n} block(s)", flush=True)
            page_failures, took = run_page(page, blocks, bin_dir, scratch, packages)
            print(f"check_docs: {page}: {'FAIL' if page_failures else 'ok'} in {took:.0f} s",
                  flush=True)
            failures += page_failures
            if page == "README.md" and args.venv and not page_failures:
                failures += check_quick_start_tensorboard(scratch / "README-md", args.venv)
        failures += check_facts(bin_dir)
    finally:
        if args.keep or failures:
            print(f"check_docs: scratch copies kept in {scratch}")
        else:
            shutil.rmtree(scratch, ignore_errors=True)
    print(f"check_docs: {runnable} block(s) run, {len(skipped)} skipped, "
          f"{len(FACTS)} fact(s) checked")
    for b in skipped:
        print(f"  skipped {b.page}:{b.line}: {b.skip}")
    for f in failures:
        print(f"check_docs: FAIL {f}")
    return 1 if failures else 0


def check_quick_start_tensorboard(work: Path, venv: Path) -> list[str]:
    """The quick-start run's tb/ as TensorBoard reads it, against its metrics.csv."""
    run = work / "runs" / "quick"
    res = subprocess.run([str(venv / "bin" / "python"), str(ROOT / "scripts" /
                          "check_tensorboard.py"), str(run)], capture_output=True, text=True)
    sys.stdout.write(res.stdout)
    if res.returncode != 0:
        return [f"TensorBoard scalars of the quick-start run ({run}):\n{res.stdout}{res.stderr}"]
    return []


if __name__ == "__main__":
    sys.exit(main())
