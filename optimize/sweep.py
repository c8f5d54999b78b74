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
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from capaman_sim.calibration import Calibration, calibrated_model
from capaman_sim.cases import case_from_dict, load_case
from capaman_sim.errors import CapamanError, ModelError, one_line
from capaman_sim.model import RobotParameters, custom_model
from capaman_sim.trajectory import DEFAULT_REST

from .methods import DEFAULT_BUDGETS, check_budget, run_method
from .problem import DEFAULT_SAMPLES
from .results import NAME_PARTS, result_name, save_document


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
    method, and optionally weights, seed, budget, measure, samples, rest, model or model_xml,
    calibration) and
    return its result document. Nothing is written here: the caller (the client of a cluster)
    saves the document (:func:`run_sweep`), so results never land on a worker's disk."""
    params = _job_parameters(job)
    case = job_case(job)
    kwargs = {key: job[key] for key in ("weights", "budget", "measure", "samples", "rest", "limits")
              if job.get(key) is not None}
    result = run_method(job["method"], params, case, seed=job.get("seed", 0), progress=progress,
                        calibration=job_calibration(job), **kwargs)
    return result.to_json()


def job_result_name(job: dict, case=None) -> str:
    """The file name of a job's result (:func:`optimize.results.result_name`): the case key,
    the method, the seed and every setting that is not at its default."""
    case = case or job_case(job)
    method = job["method"]
    settings = {"weights": job.get("weights"), "measure": job.get("measure"),
                "budget": None if job.get("budget") in (None, DEFAULT_BUDGETS.get(method)) else job["budget"],
                "samples": None if job.get("samples") in (None, DEFAULT_SAMPLES) else job["samples"],
                "model": custom_model(job.get("model")), "calibration": (job.get("calibration") or {}).get("name")}
    settings.update({key: job[key] for key in NAME_PARTS if key not in settings and key in job})
    return result_name(case, method, job.get("seed", 0), settings)


def _save(job: dict, document: dict) -> dict:
    """Save a job's result into its ``out`` folder, here (the client), and note where."""
    if job.get("out") is not None:
        path = Path(job["out"]) / job_result_name(job)
        save_document(path, document)
        document["path"] = str(path)
    return document


@contextlib.contextmanager
def executor_for(workers: int | None = None, dask_address: str | None = None):
    """The executor a sweep runs on: Dask's when an address is given, else local processes
    (``workers`` of them; 1 means None: run in this process)."""
    if dask_address:
        try:
            from distributed import Client
        except ImportError:
            raise CapamanError("a Dask address needs the 'distributed' package (pip install 'capaman-sim[dask]')") from None
        try:  # a bad address is a ValueError or TypeError (scheme, port), an unreachable one an OSError
            client = Client(dask_address, timeout="10s")
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            raise CapamanError(f"cannot reach the Dask scheduler at {dask_address!r}: {one_line(exc)}") from None
        try:
            yield client.get_executor()
        finally:
            client.close()
    elif workers == 1:
        yield None  # run in this process, in order
    else:
        # forkserver, not fork: a process that has run slsqp holds JAX's threads, and a forked
        # child of it can deadlock
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("forkserver")) as pool:
            yield pool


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


def run_sweep(jobs: list[dict], workers: int | None = None, dask_address: str | None = None, progress=None,
              job_progress=None) -> list[dict]:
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
        results = [None] * len(jobs)
        try:
            for done, future in enumerate(as_completed(futures), start=1):
                i = futures[future]
                results[i] = _save(jobs[i], future.result())
                if progress is not None:
                    progress(done, len(jobs), jobs[i], results[i])
        except KeyboardInterrupt:
            for future in futures:
                future.cancel()
            raise
    return results
