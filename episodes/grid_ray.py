"""An evaluation grid's episodes as tasks on a Ray cluster (``chorus eval GRID --ray ADDRESS``).

Ray schedules; this module only submits. Each episode is one Ray task of one CPU, played by
``grid.play_job`` in a Ray worker process, which builds its simulator and controller once and keeps them
for the episodes it plays after (as a pool worker does). In-process episodes use no bus, so no router
port is taken on a node. The policies travel through Ray's object store (their policy.json and
weights, put once per grid), so a node needs the chorus package, not the run directories; the outcome
and its video come back to this process, which writes the results file exactly as the local pool does.
At most as many tasks as the cluster has CPUs are submitted at a time, so that Ctrl-C leaves only the
episodes under way to finish.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import signal
import socket
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from episodes.batch import EvalConfig
from policy_service.checkpoint import POLICY_FILE

if TYPE_CHECKING:
    from episodes.grid import Job, Played, Writer

LOCAL = "local"  # a Ray instance started by this command on this machine
AUTO = "auto"  # the cluster this machine is a node of (Ray finds it)
CONNECT_TIMEOUT_S = 5.0
# A grid's objects are its policies and videos, a few MB each; Ray's default reserves 30 % of the memory.
LOCAL_OBJECT_STORE_BYTES = 512 * 2**20
LOCAL_START_TRIES = 3
SERVED_FILES = (f"{POLICY_FILE}.json", f"{POLICY_FILE}.safetensors")  # what Policy.load reads


class RayUnavailable(RuntimeError):
    pass


def check_reachable(address: str) -> None:
    """Refuse at once an address that is not one or where nothing answers: Ray itself retries an
    unreachable cluster for minutes."""
    if address == AUTO:
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise RayUnavailable(f"--ray {address!r}: give ray://HOST:PORT (Ray Client), HOST:PORT (the head's GCS), "
                             f"{AUTO} or {LOCAL}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as error:
        raise RayUnavailable(f"--ray {address}: nothing answers at {host}:{port} ({error.strerror or error})") from None


def policy_files(path: Path) -> dict[str, bytes]:
    missing = [name for name in SERVED_FILES if not (path / name).is_file()]
    if missing:
        raise ValueError(f"policy {path}: no {', '.join(missing)}")
    return {name: (path / name).read_bytes() for name in SERVED_FILES}


def materialized(files: dict[str, bytes]) -> Path:
    """The policy ``files`` as a directory on this node, written once per content."""
    digest = hashlib.sha256(b"".join(files[name] for name in sorted(files))).hexdigest()[:16]
    directory = Path(tempfile.gettempdir()) / "chorus-ray-policies" / digest
    if not directory.is_dir():
        directory.parent.mkdir(parents=True, exist_ok=True)
        scratch = Path(tempfile.mkdtemp(dir=directory.parent))
        for name, content in files.items():
            (scratch / name).write_bytes(content)
        try:
            os.rename(scratch, directory)
        except OSError:  # another worker of this node wrote it first
            for name in files:
                (scratch / name).unlink()
            scratch.rmdir()
    return directory


def play_shipped(files: dict[str, bytes], config: EvalConfig, seed: int, video_title: str | None) -> Played:
    from episodes.grid import play_job

    return play_job(dataclasses.replace(config, policy=materialized(files)), seed, video_title)


def start_local(cpus: int) -> None:
    """A new Ray instance on this machine. Ray gives its node a fixed 30 s to register, which a loaded
    machine can miss: then it is started again (the processes of the failed start stay idle until this
    command exits, when Ray's reaper ends them)."""
    import ray

    for attempt in range(1, LOCAL_START_TRIES + 1):
        try:
            ray.init(address=LOCAL, num_cpus=cpus, include_dashboard=False, log_to_driver=False,
                     object_store_memory=LOCAL_OBJECT_STORE_BYTES)
            return
        except Exception as error:  # Ray raises a bare Exception for a node that missed its start
            ray.shutdown()
            if "timed out during startup" not in str(error) or attempt == LOCAL_START_TRIES:
                raise RayUnavailable(f"--ray local: {error} ({attempt} tries)") from None


def run_on_ray(address: str, jobs: list[Job], write: Writer, local_cpus: int) -> None:
    """Play ``jobs`` on the cluster at ``address`` (``ray://HOST:PORT``, ``auto``, or LOCAL: a new instance
    here with ``local_cpus`` CPUs), ``write`` each as it ends."""
    try:
        import ray
    except ImportError:
        raise RayUnavailable("--ray needs Ray: pip install 'chorus[ray]'") from None
    on_sigterm = signal.getsignal(signal.SIGTERM)
    if address == LOCAL:
        start_local(local_cpus)
    else:
        check_reachable(address)
        try:
            ray.init(address=address, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as error:
            raise RayUnavailable(f"--ray {address}: {error}") from None
    signal.signal(signal.SIGTERM, on_sigterm)  # ray.init installs its own; a kill stops as Ctrl-C does
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(play_shipped)
        shipped = {path: ray.put(policy_files(path)) for path in {job.cell.config.policy for job in jobs}}
        capacity = max(1, int(ray.cluster_resources().get("CPU", 1)))
        queue = iter(jobs)
        running: dict = {}

        def submit() -> None:
            job = next(queue, None)
            if job is not None:
                ref = remote.remote(shipped[job.cell.config.policy], job.cell.config, job.seed, job.video_title)
                running[ref] = job

        for _ in range(capacity):
            submit()
        try:
            while running:
                (ready,), _ = ray.wait(list(running), num_returns=1)
                job = running.pop(ready)
                write(job, ray.get(ready))
                submit()
        except KeyboardInterrupt:
            for ref, job in running.items():  # the episodes under way finish and are written
                write(job, ray.get(ref))
            raise
    finally:
        ray.shutdown()
