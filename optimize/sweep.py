"""Sweeps of independent runs (cases x methods x weights x seeds) through an executor.

Local processes by default (``concurrent.futures.ProcessPoolExecutor``); a Dask distributed
cluster when its scheduler address is given, through ``Client.get_executor()``, which offers the
same ``submit`` / ``Future`` interface. Each job is a plain dict and each result a plain dict
(the result JSON), so both travel to any worker; a job can carry its case definition and the
self-contained model text, so that a worker on another machine needs neither file. Results come
back to the caller, which writes them into ``out`` on its own disk.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import time
from concurrent.futures import FIRST_COMPLETED, CancelledError, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from capaman_sim.calibration import Calibration, calibrated_model
from capaman_sim.cases import case_from_dict, load_case
from capaman_sim.errors import CapamanError, ModelError, one_line
from capaman_sim.model import RobotParameters, custom_model
from capaman_sim.trajectory import DEFAULT_REST, OPTIMISER_SAMPLES

from .methods import DEFAULT_BUDGETS, check_budget, run_method
from .results import NAME_PARTS, result_name, save_document

WORKER_WAIT = 30.0  # s: how long a Dask sweep waits for a first worker, or for one after all left
POLL = 1.0  # s between checks of a running sweep's cluster
IMPORT_CHECK = "__import__('optimize.sweep') and None"  # evaluated on every Dask worker before any job


class SweepError(CapamanError):
    """A sweep that cannot go on: its workers are gone, cannot run the package, or a job failed
    on one (the results finished before are saved)."""


def job_case(job: dict):
    """The case of a job: its ``case_definition`` (what a job sent to another machine carries),
    else ``case`` (a number, name or case file)."""
    if job.get("case_definition") is not None:
        return case_from_dict(job["case_definition"], f"{job.get('case_key') or 'case'}.toml")
    return load_case(job["case"])


def job_calibration(job: dict) -> Calibration | None:
    """The calibration record a job carries (``calibration``, :meth:`Calibration.to_json`), or None."""
    return Calibration.from_json(job["calibration"]) if job.get("calibration") is not None else None


def _job_parameters(job: dict) -> RobotParameters:
    """The robot of a job: its ``model_xml`` (and ``model_assets``), the self-contained model text
    the client sends so that a worker on another machine needs no model file (written under the
    job's calibration already), else the file ``model``, else the default model, under the job's
    recorded ``calibration`` (applied as recorded, never refitted)."""
    if job.get("model_xml") is not None:
        import mujoco

        try:
            model = mujoco.MjModel.from_xml_string(job["model_xml"], dict(job.get("model_assets") or {}))
        except ValueError as exc:
            raise ModelError(f"the job's model does not compile: {one_line(exc)}") from None
        return RobotParameters.from_model(model)
    return RobotParameters.from_model(calibrated_model(job.get("model"), job_calibration(job) or "nominal")[0])


def run_job(job: dict, progress=None) -> dict:
    """Run one optimisation described by ``job`` (keys: case or case_definition and case_key,
    method, and optionally weights, seed, budget, measure, samples, rest, seeding (the GA's), model or model_xml,
    calibration) and
    return its result document. Nothing is written here: the caller (the client of a cluster)
    saves the document (:func:`run_sweep`), so results never land on a worker's disk."""
    params = _job_parameters(job)
    case = job_case(job)
    kwargs = {
        key: job[key]
        for key in ("weights", "budget", "measure", "samples", "rest", "seeding", "limits")
        if job.get(key) is not None
    }
    result = run_method(
        job["method"],
        params,
        case,
        seed=job.get("seed", 0),
        progress=progress,
        calibration=job_calibration(job),
        **kwargs,
    )
    return result.to_json()


def job_result_name(job: dict, case=None) -> str:
    """The file name of a job's result (:func:`optimize.results.result_name`): the case key,
    the method, the seed and every setting that is not at its default."""
    case = case or job_case(job)
    method = job["method"]
    settings = {
        "weights": job.get("weights"),
        "measure": job.get("measure"),
        "budget": None if job.get("budget") in (None, DEFAULT_BUDGETS.get(method)) else job["budget"],
        "samples": None if job.get("samples") in (None, OPTIMISER_SAMPLES) else job["samples"],
        "model": custom_model(job.get("model")),
        "calibration": (job.get("calibration") or {}).get("name"),
    }
    settings.update({key: job[key] for key in NAME_PARTS if key not in settings and key in job})
    return result_name(case, method, job.get("seed", 0), settings)


def _save(job: dict, document: dict) -> dict:
    """Save a job's result into its ``out`` folder, here (the client), and note where."""
    if job.get("out") is not None:
        path = Path(job["out"]) / job_result_name(job)
        save_document(path, document)
        document["path"] = str(path)
    return document


class _Cluster:
    """The health of a Dask cluster during a sweep: :meth:`check` raises :class:`SweepError` when
    the client has lost its scheduler, or when no worker has been connected for
    :data:`WORKER_WAIT` seconds."""

    def __init__(self, client, address: str):
        self.client, self.address = client, address
        self.workerless_since: float | None = None  # time.monotonic() when the last worker left

    def workers(self) -> int:
        try:
            return len(self.client.scheduler_info(n_workers=-1).get("workers", {}))
        except Exception as exc:  # the scheduler is gone: the comm's own errors, of many types
            raise SweepError(
                f"lost the Dask scheduler at {self.address} ({type(exc).__name__}: {one_line(exc) or 'no answer'})"
            ) from None

    def check(self) -> None:
        if self.client.status not in ("running", "newly-created"):
            raise SweepError(
                f"lost the Dask scheduler at {self.address} (client {self.client.status}); "
                "the results finished before are saved"
            )
        if self.workers():
            self.workerless_since = None
        elif self.workerless_since is None:
            self.workerless_since = time.monotonic()
        elif time.monotonic() - self.workerless_since > WORKER_WAIT:
            raise SweepError(
                f"the Dask scheduler at {self.address} has had no worker for {WORKER_WAIT:g} s; "
                "the results finished before are saved"
            )


def _connect(dask_address: str):
    """A Dask client on ``dask_address`` with at least one worker that can import this package,
    each checked within :data:`WORKER_WAIT` seconds. Raises :class:`CapamanError`."""
    try:
        from distributed import Client
    except ImportError:
        raise CapamanError("a Dask address needs the 'distributed' package (pip install 'capaman-sim[dask]')") from None
    try:  # a bad address is a ValueError or TypeError (scheme, port), an unreachable one an OSError
        client = Client(dask_address, timeout="10s")
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise CapamanError(f"cannot reach the Dask scheduler at {dask_address!r}: {one_line(exc)}") from None
    try:
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT)
        except TimeoutError:
            raise SweepError(
                f"the Dask scheduler at {dask_address} has no workers (none joined within {WORKER_WAIT:g} s)"
            ) from None
        try:  # a worker that cannot import the package would fail every job in its own log only
            client.run(eval, IMPORT_CHECK)
        except Exception as exc:
            raise SweepError(
                f"a Dask worker of {dask_address} cannot run this package "
                f"({type(exc).__name__}: {one_line(exc)}): install capaman-sim on every worker"
            ) from None
    except BaseException:
        client.close()
        raise
    return client


@contextlib.contextmanager
def executor_for(workers: int | None = None, dask_address: str | None = None):
    """The executor a sweep runs on: Dask's when an address is given (its cluster checked first:
    :func:`_connect`; the executor's ``cluster`` attribute then checks it while the sweep runs),
    else local processes (``workers`` of them; 1 means None: run in this process)."""
    if dask_address:
        client = _connect(dask_address)
        try:
            executor = client.get_executor()
            executor.cluster = _Cluster(client, dask_address)
            yield executor
        finally:
            with contextlib.suppress(Exception):  # a scheduler already gone: nothing left to close
                client.close(timeout=5)
    elif workers == 1:
        yield None  # run in this process, in order
    else:
        # forkserver, not fork: a process that has run slsqp holds JAX's threads, and a forked
        # child of it can deadlock
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("forkserver")) as pool:
            yield pool


def _job_label(job: dict) -> str:
    return f"{job.get('case_key') or job.get('case')} {job.get('method')}"


def _result(future, job: dict) -> dict:
    """A finished future's result document; a worker's failure as one :class:`SweepError` line
    (a job's own :class:`CapamanError` as it is)."""
    try:
        return future.result()
    except CapamanError:
        raise
    except BrokenProcessPool:
        raise SweepError(
            f"a worker process died while running {_job_label(job)} (BrokenProcessPool: killed, or out "
            "of memory); the results finished before are saved"
        ) from None
    except CancelledError:
        raise SweepError(
            f"the job {_job_label(job)} was cancelled: its scheduler is gone; the results finished before are saved"
        ) from None
    except Exception as exc:  # KilledWorker, a comm error, a worker's own exception
        raise SweepError(
            f"the job {_job_label(job)} failed on its worker ({type(exc).__name__}: {one_line(exc)}); "
            "the results finished before are saved"
        ) from None


def check_budgets(jobs: list[dict]) -> None:
    """Refuse, before any job runs, a job whose explicit budget is below its method's minimum
    (one line, :func:`optimize.methods.check_budget`), so that a sweep never stops half-way with
    some results written."""
    robots = {}
    for job in jobs:
        if job.get("budget") is None:
            continue  # a method's default budget is far above its minimum
        key = (job.get("model"), repr(job.get("calibration")), hash(job.get("model_xml")))
        if key not in robots:
            robots[key] = _job_parameters(job)
        check_budget(job["method"], robots[key], job_case(job), job["budget"], job.get("rest") or DEFAULT_REST)


def run_sweep(
    jobs: list[dict], workers: int | None = None, dask_address: str | None = None, progress=None, job_progress=None
) -> list[dict]:
    """Results of ``jobs`` in their order; ``progress(done, total, job, result)`` after each.
    ``job_progress(text)`` receives the optimisers' own progress lines when jobs run in this
    process (``workers=1``). A job's ``out`` (None: not saved) must name a folder: an empty one is
    refused before anything runs."""
    for job in jobs:
        if job.get("out") is not None and not str(job["out"]).strip():
            raise CapamanError(f"the output folder is empty ({job['out']!r}): name a folder for the results")
    check_budgets(jobs)
    with executor_for(workers, dask_address) as executor:
        if executor is None:
            results = []
            for done, job in enumerate(jobs, start=1):
                results.append(_save(job, run_job(job, job_progress)))
                if progress is not None:
                    progress(done, len(jobs), job, results[-1])
            return results
        futures = {executor.submit(run_job, job): i for i, job in enumerate(jobs)}
        saved: dict[int, dict] = {}  # job index -> its result, as the jobs finish
        pending, done = set(futures), 0
        cluster = getattr(executor, "cluster", None)
        try:
            while pending:
                finished, pending = wait(pending, timeout=POLL, return_when=FIRST_COMPLETED)
                for future in finished:
                    i = futures[future]
                    saved[i] = _save(jobs[i], _result(future, jobs[i]))
                    done += 1
                    if progress is not None:
                        progress(done, len(jobs), jobs[i], saved[i])
                if not finished and cluster is not None:
                    cluster.check()
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    return [saved[i] for i in range(len(jobs))]
