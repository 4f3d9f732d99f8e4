"""The fault campaign (`make faults`): every fault kind, its trials, how many the factory survived.

One row per fault kind, then ``faults: N of N survived, 0 lost``. A trial survives when the
factory answers the fault the way README "Faults" says (a clear message, no traceback, nothing
earlier damaged) and, once the fault is gone, a rerun ends with every array equal, bit for bit,
to a clean run's. Not part of `make test` (it takes tens of minutes on 2 cores); the small
version of each case is `tests/faults/test_faults_small.py`.

    python tests/faults/campaign.py [--only KIND,...] [--kill-trials 10] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from faultlib import EXE, arrays_of, corpus, judge, run_bad, same_arrays, tree_hash  # noqa: E402

BIN = Path(sys.executable).parent
ARGS = ["--actions", "open,pour", "--clips", "1", "--frames", "8", "--size", "96x72", "--seed", "5"]
TRAIN = ["--action", "open", "--backbone", "vjepa-tiny", "--epochs", "3", "--batch-size", "4", "--threads", "1"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout: float) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        try:
            with urllib.request.urlopen(url, timeout=2):
                return True
        except OSError:
            time.sleep(0.5)
    return False


class Campaign:
    def __init__(self, work: Path, seed: int) -> None:
        self.work = work
        self.rng = random.Random(seed)
        self.rows: list[tuple[str, int, int, list[str]]] = []
        self.procs: list[subprocess.Popen] = []
        self.env = {**os.environ, "COLUMNS": "200"}

    # -- infrastructure ---------------------------------------------------------------------------

    def start_prefect(self) -> None:
        """One `prefect server start` for the whole campaign (each run would start its own otherwise)."""
        port = free_port()
        home = self.work / "prefect-home"
        env = {**self.env, "PREFECT_HOME": str(home), "PREFECT_UI_ENABLED": "false"}
        env.pop("PREFECT_API_URL", None)
        log = open(self.work / "prefect-server.log", "w")
        self.procs.append(subprocess.Popen([str(BIN / "prefect"), "server", "start", "--host", "127.0.0.1", "--port", str(port)],
                                           env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
        url = f"http://127.0.0.1:{port}/api"
        if not wait_http(url + "/health", 180):
            raise SystemExit("the campaign's Prefect server did not start")
        self.env.update(PREFECT_API_URL=url, PREFECT_HOME=str(home))

    def stop(self) -> None:
        for p in self.procs:
            try:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(timeout=20)
            except (ProcessLookupError, subprocess.TimeoutExpired, PermissionError):
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass

    def run(self, out: Path, *extra: str, timeout: float = 1200) -> subprocess.CompletedProcess:
        return subprocess.run([EXE, "run", "--out", str(out), *ARGS, *extra], capture_output=True, text=True,
                              env=self.env, timeout=timeout)

    def start(self, argv: list[str], **kw) -> subprocess.Popen:
        return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=self.env,
                                start_new_session=True, **kw)

    def row(self, kind: str, results: list[str]) -> None:
        """results: one entry per trial, '' for survived, else why it was lost."""
        lost = [r for r in results if r]
        self.rows.append((kind, len(results), len(results) - len(lost), lost))
        print(f"  {kind}: {len(results) - len(lost)} of {len(results)} survived", flush=True)
        for why in lost:
            print(f"    lost: {why}", flush=True)

    # -- the reference --------------------------------------------------------------------------

    def clean(self) -> Path:
        ref = self.work / "clean.zarr"
        if not ref.exists():
            t0 = time.time()
            p = self.run(ref, "--strict")
            if p.returncode != 0:
                raise SystemExit(f"the clean run failed:\n{p.stdout[-2000:]}{p.stderr[-2000:]}")
            self.clean_s = time.time() - t0
        return ref

    def check(self, out: Path, ref: Path) -> str:
        try:
            bad = same_arrays(out, ref)
        except Exception as exc:  # noqa: BLE001 - a dataset that does not read back is a loss
            return f"{out.name} does not read back: {type(exc).__name__}: {exc}"
        return f"{out.name}: arrays differ from the clean run: {bad[:5]}" if bad else ""

    # -- fault kinds ----------------------------------------------------------------------------

    def kill_run(self, trials: int) -> None:
        ref = self.clean()
        results = []
        for i in range(trials):
            out = self.work / f"killed-{i}.zarr"
            delay = self.rng.uniform(2.0, max(3.0, 0.9 * self.clean_s))
            p = self.start([EXE, "run", "--out", str(out), *ARGS])
            time.sleep(delay)
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            done = done_steps(out)
            again = self.run(out, "--strict")
            why = f"trial {i} (killed at {delay:.1f} s): rerun exit {again.returncode}: {again.stderr[-300:]}" if again.returncode else ""
            results.append(why or self.check(out, ref))
            print(f"    kill trial {i}: killed at {delay:.1f} s with {done} steps done -> "
                  f"{'survived' if not results[-1] else 'LOST'}", flush=True)
        self.row(f"SIGKILL of embodiswap run at random points", results)

    def kill_train(self, trials: int) -> None:
        ref = self.clean()
        data = self.work / "train-data.zarr"
        if not data.exists():
            shutil.copytree(ref, data)
            p = subprocess.run([EXE, "run", "--out", str(data), "--actions", "open", "--clips", "2", "--frames", "8",
                                "--size", "96x72", "--seed", "6", "--strict"], capture_output=True, text=True, env=self.env)
            if p.returncode:
                raise SystemExit(f"the training data run failed: {p.stderr[-1000:]}")
        base = self.work / "model-clean"
        t0 = time.time()
        p = subprocess.run([EXE, "train", "--data", str(data), "--out", str(base), *TRAIN], capture_output=True, text=True, env=self.env)
        train_s = time.time() - t0
        if p.returncode:
            raise SystemExit(f"the clean training run failed: {p.stdout[-1500:]}{p.stderr[-1500:]}")
        results = []
        for i in range(trials):
            out = self.work / f"model-killed-{i}"
            delay = self.rng.uniform(0.4, 0.9) * train_s
            k = self.start([EXE, "train", "--data", str(data), "--out", str(out), *TRAIN])
            if i < trials - 1:  # after the first checkpoint (so the rerun resumes from it), then a random moment
                end = time.time() + 600
                while time.time() < end and not (out / "checkpoint.pt").is_file() and k.poll() is None:
                    time.sleep(0.1)
                delay = self.rng.uniform(0.0, 1.5)
            time.sleep(delay)
            os.killpg(k.pid, signal.SIGKILL)
            k.wait()
            had = (out / "checkpoint.pt").is_file()
            again = subprocess.run([EXE, "train", "--data", str(data), "--out", str(out), *TRAIN], capture_output=True,
                                   text=True, env=self.env)
            if again.returncode:
                results.append(f"trial {i}: rerun exit {again.returncode}: {again.stderr[-300:]}")
                continue
            results.append(same_weights(base / "model.pt", out / "model.pt"))
            print(f"    train kill trial {i}: killed {'after a checkpoint' if had else 'before any checkpoint'} -> "
                  f"{'survived' if not results[-1] else 'LOST'}", flush=True)
        self.row("SIGKILL during embodiswap train", results)

    def disk_full(self) -> None:
        ref = self.clean()
        mnt = self.work / "small-fs"
        mnt.mkdir(exist_ok=True)
        size_kb = max(64, du_kb(ref) // 3)
        how = "tmpfs"
        if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(mnt)], capture_output=True).returncode:
            how = "RLIMIT_FSIZE"
        out = mnt / "full.zarr"
        results = []
        try:
            if how == "tmpfs":
                p = self.run(out)
            else:  # no mount here: a child whose files may not grow past the limit (writes fail with EFBIG)
                p = subprocess.run([EXE, "run", "--out", str(out), *ARGS], capture_output=True, text=True, env=self.env,
                                   preexec_fn=lambda: _limit_file_size(size_kb * 1024))
            text = p.stdout + p.stderr
            if "Traceback (most recent call last)" in text:
                results.append(f"{how}: a traceback reached the terminal: {text[-600:]}")
            elif p.returncode == 0 and "failed" not in text:
                results.append(f"{how}: the run claimed success on a full disk: {text[-300:]}")
            elif not any(w in text for w in ("No space left", "too large", "File too large", "free space")):
                results.append(f"{how}: the message does not say the disk is full: {text[-400:]}")
            else:
                if how == "tmpfs":
                    subprocess.run(["mount", "-o", "remount,size=256m", str(mnt)], check=True)
                    again = self.run(out, "--strict")
                else:
                    again = self.run(out, "--strict")
                results.append(f"{how}: rerun with space exit {again.returncode}: {again.stderr[-300:]}" if again.returncode
                               else self.check(out, ref))
        finally:
            if how == "tmpfs":
                subprocess.run(["umount", str(mnt)], capture_output=True)
        self.row(f"disk full ({how}, {size_kb} kB)", results)

    def damaged_chunks(self, trials: int) -> None:
        ref = self.clean()
        results = []
        for i in range(trials):
            for fault in ("corrupted", "deleted"):
                out = self.work / f"damaged-{fault}-{i}.zarr"
                shutil.copytree(ref, out)
                chunks = sorted(p for p in (out / "clips").rglob("c.*") if p.is_file())
                victim = self.rng.choice(chunks)
                rel = victim.relative_to(out / "clips")
                clip, array = rel.parts[0], "/".join(rel.parts[1:-1])
                if fault == "deleted":
                    victim.unlink()
                else:
                    blob = bytearray(victim.read_bytes())
                    blob[self.rng.randrange(len(blob))] ^= 0xFF
                    victim.write_bytes(bytes(blob))
                info = subprocess.run([EXE, "info", str(out), "--verify"], capture_output=True, text=True, env=self.env)
                if info.returncode != 1 or clip not in info.stdout or array not in info.stdout or "--repair" not in info.stdout:
                    results.append(f"{fault} {clip}/{array}: info --verify did not name it (exit {info.returncode})")
                    continue
                p = self.run(out, "--repair", "--strict")
                results.append(f"{fault} {clip}/{array}: --repair exit {p.returncode}: {p.stderr[-300:]}" if p.returncode
                               else self.check(out, ref))
        self.row("corrupted or deleted chunk (found by info --verify, named, repaired)", results)

    def dask_worker_killed(self, trials: int) -> None:
        ref = self.clean()
        results = []
        for i in range(trials):
            port = free_port()
            sched = self.start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"])
            workers = [self.start([str(BIN / "dask"), "worker", f"tcp://127.0.0.1:{port}", "--nworkers", "1", "--nthreads", "1",
                                   "--no-dashboard"]) for _ in range(2)]
            try:
                time.sleep(8)
                out = self.work / f"dask-killed-{i}.zarr"
                run = self.start([EXE, "run", "--out", str(out), *ARGS, "--runner", "dask", "--dask-address", f"tcp://127.0.0.1:{port}"])
                end = time.time() + 600  # mid-run: once a few steps are done
                while time.time() < end and done_steps(out) < 3 + i and run.poll() is None:
                    time.sleep(0.2)
                at = done_steps(out)
                victim = workers[0]
                for child in _children(victim.pid):  # the worker process itself, below the nanny
                    os.kill(child, signal.SIGKILL)
                text = run.communicate(timeout=1200)[0]
                if "Traceback (most recent call last)" in text:
                    results.append(f"trial {i}: a traceback reached the terminal: {text[-500:]}")
                    continue
                after = done_steps(out)
                again = self.run(out, "--strict", "--runner", "dask", "--dask-address", f"tcp://127.0.0.1:{port}")
                results.append(f"trial {i}: rerun exit {again.returncode}: {again.stderr[-300:]}" if again.returncode
                               else self.check(out, ref))
                print(f"    dask trial {i}: worker killed with {at} steps done; the run ended with {after} done "
                      f"(exit {run.returncode}) -> {'survived' if not results[-1] else 'LOST'}", flush=True)
            finally:
                for p in [*workers, sched]:
                    try:
                        os.killpg(p.pid, signal.SIGTERM)
                        p.wait(timeout=20)
                    except (ProcessLookupError, subprocess.TimeoutExpired):
                        os.killpg(p.pid, signal.SIGKILL)
        self.row("Dask worker SIGKILLed mid-run", results)

    def two_runs(self) -> None:
        ref = self.clean()
        results = []
        for wait in (False, True):
            out = self.work / f"two-{'wait' if wait else 'refuse'}.zarr"
            first = self.start([EXE, "run", "--out", str(out), *ARGS, "--json"])
            deadline = time.time() + 120
            while time.time() < deadline and not (out / ".embodiswap-run.lock").is_file():
                time.sleep(0.2)
            time.sleep(1.0)
            second = self.run(out, "--json", *(["--wait-lock", "1200"] if wait else []))
            text1 = first.communicate(timeout=1200)[0]
            if first.returncode:
                results.append(f"the first run failed: {text1[-300:]}")
                continue
            if not wait:
                if second.returncode != 2 or f"PID {first.pid}" not in second.stderr or "since" not in second.stderr:
                    results.append(f"the second run did not refuse naming the holder: exit {second.returncode}, {second.stderr[-300:]}")
                    continue
            else:
                import json

                summary = json.loads(second.stdout[second.stdout.index("{"):]) if "{" in second.stdout else {}
                if second.returncode or summary.get("steps_ran", -1) != 0:
                    results.append(f"the waiting run redid steps or failed: exit {second.returncode}, ran {summary.get('steps_ran')}")
                    continue
            results.append(self.check(out, ref))
        self.row("two runs on one dataset (refused, then waiting)", results)

    def bad_inputs(self) -> None:
        ref = self.clean()
        ds = self.work / "bad-input.zarr"
        shutil.copytree(ref, ds)
        results = []
        for case in corpus(ds, self.work / "bad-files"):
            before = tree_hash(ds)
            rc, text = run_bad(case)
            why = judge(case, rc, text)
            if not why and tree_hash(ds) != before:
                why = "the existing dataset changed"
            results.append(f"{case.kind}: {why}" if why else "")
        self.row(f"bad input ({len(results)} kinds)", results)

    def server_load(self) -> None:
        p = subprocess.run([str(BIN / "pytest"), "-q", "-p", "no:cacheprovider", str(Path(__file__).parent / "check_server_load.py")],
                           capture_output=True, text=True, env={k: v for k, v in self.env.items() if k != "PREFECT_API_URL"})
        self.row("four runs at once on one prefect server start", ["" if p.returncode == 0 else p.stdout[-600:]])


def done_steps(path: Path) -> int:
    """Steps marked done over all clips of a dataset (0 when it cannot be read yet)."""
    from embodiswap.storage.dataset import Dataset

    try:
        ds = Dataset.open(path, "r")
        return sum(m.status == "done" for c in ds.clip_ids() for m in ds.clip(c).steps().values())
    except Exception:  # noqa: BLE001 - not created yet, or mid-write
        return 0


def same_weights(a: Path, b: Path) -> str:
    import torch

    x, y = torch.load(a, map_location="cpu", weights_only=False), torch.load(b, map_location="cpu", weights_only=False)
    flat = lambda d, pre="": {f"{pre}{k}": v for k, v in d.items()} if isinstance(d, dict) else {pre: d}  # noqa: E731
    x, y = flat(x), flat(y)

    def tensors(d):
        out = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update({f"{k}.{kk}": vv for kk, vv in tensors(v).items()})
            elif torch.is_tensor(v):
                out[k] = v
        return out

    tx, ty = tensors(x), tensors(y)
    if tx.keys() != ty.keys() or not tx:
        return f"model.pt holds other tensors ({len(tx)} against {len(ty)})"
    bad = [k for k in tx if not torch.equal(tx[k], ty[k])]
    return f"weights differ from the uninterrupted run: {bad[:3]}" if bad else ""


def du_kb(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) // 1024


def _limit_file_size(n: int) -> None:
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead of killing
    resource.setrlimit(resource.RLIMIT_FSIZE, (n, n))


def _children(pid: int) -> list[int]:
    import psutil

    try:
        return [c.pid for c in psutil.Process(pid).children(recursive=True)] or [pid]
    except psutil.Error:
        return [pid]


def snapshot(work: Path) -> str:
    """Copy the package's source folders into ``work/snapshot`` and put them first on the path of
    every process the campaign starts (runs, workers, servers): the clean run and the faulted runs
    then use the same code even while the working tree changes under them. Returns a description."""
    repo = Path(__file__).resolve().parents[2]
    dest = work / "snapshot" / "embodiswap"
    shutil.rmtree(dest, ignore_errors=True)
    for folder in ("flows", "models", "robots", "storage", "tasks"):
        shutil.copytree(repo / folder, dest / folder, ignore=shutil.ignore_patterns("__pycache__"))
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(dest.parent), os.environ.get("PYTHONPATH", "")]))
    sys.path.insert(0, str(dest.parent))
    head = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    return f"code: a snapshot of the working tree at {time.strftime('%H:%M')} (HEAD {head}) in {dest}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="comma-separated kinds: kill,train,disk,chunks,dask,two,bad,load")
    parser.add_argument("--kill-trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", default=None, help="work folder to keep (default: a temporary one, removed)")
    args = parser.parse_args()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="embodiswap-faults-"))
    work.mkdir(parents=True, exist_ok=True)
    only = set(filter(None, args.only.split(",")))
    print(snapshot(work), flush=True)
    c = Campaign(work, args.seed)
    t0 = time.time()
    try:
        c.start_prefect()
        plan = [("bad", c.bad_inputs), ("two", c.two_runs), ("chunks", lambda: c.damaged_chunks(2)), ("disk", c.disk_full),
                ("kill", lambda: c.kill_run(args.kill_trials)), ("train", lambda: c.kill_train(3)),
                ("dask", lambda: c.dask_worker_killed(2)), ("load", c.server_load)]
        for name, fn in plan:
            if only and name not in only:
                continue
            print(f"[{time.time() - t0:6.0f} s] {name} ...", flush=True)
            try:
                fn()
            except Exception as exc:  # noqa: BLE001 - a kind that cannot even run is lost, with the reason
                c.row(name, [f"the check itself failed: {type(exc).__name__}: {exc}"])
    finally:
        c.stop()
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    width = max(len(r[0]) for r in c.rows) if c.rows else 10
    print(f"\n{'fault':<{width}}  trials  survived  lost")
    for kind, n, ok, lost in c.rows:
        print(f"{kind:<{width}}  {n:>6}  {ok:>8}  {len(lost):>4}")
    total, survived = sum(r[1] for r in c.rows), sum(r[2] for r in c.rows)
    print(f"faults: {survived} of {total} survived, {total - survived} lost   ({time.time() - t0:.0f} s)")
    return 0 if survived == total else 1


if __name__ == "__main__":
    sys.exit(main())
