"""Warm-up of the guest before the tests start their processes: numba's cache, the product.

``python -m tests.vm.warmup [--product]`` (from the repository root) prints ONE JSON line:

- ``numba_import_s`` - ``import numba`` (the product's start pays it too);
- ``probe`` - :func:`tests.vm.numba_probe.probe_kernel` called once: seconds of the first call
  (compile or cache load) and of a second one, the dispatcher's cache hits and misses, its
  cache path;
- with ``--product``: ``import_s`` (``ecu.cli`` and ``plant.cli``, what the two programs
  import), ``ecu_core_s`` (``EcuCore`` of the shipped calibration: the start-up tables) and
  ``plant_s`` (the paper-fig8 simulator), the first (compile or cache load) and the mean of the
  next steps of each, and ``kernels``: every numba dispatcher found in the product's modules
  with its compiled signatures and cache hits / misses.  Stepping the core and the plant calls
  the kernels of the per-period path, so after the warm-up their cache entries exist on the
  persistent share and the programs load them instead of compiling under TCG.

The environment decides where the caches are (:func:`tests.vm.guest_env.cache_environment`:
``NUMBA_CACHE_DIR``, ``NUMBA_CPU_NAME=generic``, ``XDG_CACHE_HOME``): in the guest every command
has it; :func:`host_prewarm` runs this module on the HOST with the same variables, so the numba
entries are compiled natively (seconds, not minutes under TCG) for the ``generic`` CPU the guest
asks for, and whatever the product caches under ``XDG_CACHE_HOME`` is there for the guest too.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

#: Packages whose numba dispatchers are listed (the product).
PRODUCT_PACKAGES = ("ecu", "plant", "sbwbus", "sbwsim")
PRODUCT_STEPS = 4
REPO = Path(__file__).resolve().parents[2]


def _timed(func):
    start = time.perf_counter()
    value = func()
    return value, time.perf_counter() - start


def _cache_counts(dispatcher) -> dict:
    stats = dispatcher.stats
    return {"signatures": len(dispatcher.signatures),
            "cache_hits": sum(stats.cache_hits.values()),
            "cache_misses": sum(stats.cache_misses.values())}


def probe() -> dict:
    """Call the probe kernel twice; timings and cache counts."""
    from tests.vm.numba_probe import probe_arguments, probe_kernel
    x, a, steps = probe_arguments()
    value, first = _timed(lambda: probe_kernel(x.copy(), a, steps))
    _, second = _timed(lambda: probe_kernel(x.copy(), a, steps))
    return {"first_call_s": round(first, 3), "second_call_s": round(second, 6),
            "value": value, "cache_path": probe_kernel.stats.cache_path,
            **_cache_counts(probe_kernel)}


def product_kernels() -> dict[str, dict]:
    """Every numba dispatcher bound at module level in the product's loaded modules."""
    from numba.core.dispatcher import Dispatcher
    found = {}
    for name, module in sorted(sys.modules.items()):
        if module is None or name.split(".")[0] not in PRODUCT_PACKAGES:
            continue
        for attr, value in vars(module).items():
            if isinstance(value, Dispatcher) and getattr(value, "__module__", name) == name:
                found[f"{name}.{attr}"] = _cache_counts(value)
    return found


def product() -> dict:
    """Import the two programs' modules, build the ECU core and the plant, step both."""
    def imports():
        import ecu.cli  # noqa: F401
        import plant.cli  # noqa: F401

    _, import_s = _timed(imports)
    from ecu.calibration import load_calibration
    from ecu.fdi.core import EcuCore, EcuInputs
    from plant.scenario import load_scenario
    from plant.simulator import PlantSimulator

    core, core_s = _timed(lambda: EcuCore(load_calibration()))
    plant, plant_s = _timed(lambda: PlantSimulator(load_scenario("paper-fig8")))
    period = core.period_s
    plant_steps, ecu_steps = [], []
    for k in range(PRODUCT_STEPS):
        sample, seconds = _timed(lambda k=k: plant.step_to(k * period))
        plant_steps.append(seconds)
        inputs = EcuInputs(sample.measured_sideslip_rad, sample.measured_yaw_rate_rad_per_s,
                           sample.measured_steering_angle_rad,
                           sample.measured_steering_rate_rad_per_s, sample.torque_command_n_m,
                           sample.speed_m_per_s, valid=sample.sideslip_valid)
        ecu_steps.append(_timed(lambda inputs=inputs: core.step(inputs))[1])
    return {"import_s": round(import_s, 2), "ecu_core_s": round(core_s, 2),
            "plant_s": round(plant_s, 2),
            "plant_first_step_s": round(plant_steps[0], 3),
            "plant_next_steps_ms": round(1e3 * sum(plant_steps[1:]) / (PRODUCT_STEPS - 1), 2),
            "ecu_first_step_s": round(ecu_steps[0], 3),
            "ecu_next_steps_ms": round(1e3 * sum(ecu_steps[1:]) / (PRODUCT_STEPS - 1), 2),
            "kernels": product_kernels()}


def run(with_product: bool) -> dict:
    """The warm-up in this process (its environment decides the numba cache)."""
    from sbwbus.blas import limit_threads
    limit_threads()  # like the product's entry points: one BLAS thread, before numpy
    start = time.perf_counter()
    numba, numba_s = _timed(lambda: __import__("numba"))
    report = {"numba": numba.__version__, "numba_import_s": round(numba_s, 2),
              "cpu_name": numba.config.CPU_NAME, "cache_dir": numba.config.CACHE_DIR,
              "probe": probe()}
    if with_product:
        report["product"] = product()
    report["total_s"] = round(time.perf_counter() - start, 2)
    return report


def summary(report: dict) -> str:
    """One line for the vcan report."""
    p = report["probe"]
    text = (f"import numba {report['numba_import_s']:.1f} s; probe first call "
            f"{p['first_call_s']:.2f} s ({'cache hit' if p['cache_hits'] else 'compiled'}"
            f"{', cache miss' if p['cache_misses'] else ''}), second "
            f"{p['second_call_s'] * 1e3:.2f} ms")
    prod = report.get("product")
    if prod:
        kernels = prod["kernels"]
        hits = sum(k["cache_hits"] for k in kernels.values())
        misses = sum(k["cache_misses"] for k in kernels.values())
        text += (f"; product import {prod['import_s']:.1f} s, EcuCore {prod['ecu_core_s']:.1f} "
                 f"s, plant {prod['plant_s']:.1f} s, first steps ECU "
                 f"{prod['ecu_first_step_s']:.2f} s plant {prod['plant_first_step_s']:.2f} s, "
                 f"next ECU {prod['ecu_next_steps_ms']:.1f} ms plant "
                 f"{prod['plant_next_steps_ms']:.1f} ms; {len(kernels)} numba kernels "
                 f"({hits} cache hits, {misses} misses)")
    return text + f"; total {report['total_s']:.1f} s"


def host_prewarm(cache_dir: str | os.PathLike, with_product: bool = True,
                 timeout: float = 900.0) -> dict:
    """Run the warm-up on the HOST with the guest's numba variables; its report.

    The entries land in the guest's cache (same ``NUMBA_CACHE_DIR``, same ``generic`` CPU, the
    same source paths as the guest sees them), so the guest only loads them.

    Raises
    ------
    RuntimeError
        The warm-up failed (its stderr tail in the message).
    """
    from tests.vm.guest_env import cache_environment

    env = dict(os.environ, **cache_environment(os.fspath(cache_dir)))
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    argv = [sys.executable, "-m", "tests.vm.warmup", *(["--product"] if with_product else [])]
    proc = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"host warm-up `{' '.join(argv)}` exited {proc.returncode}:\n"
                           f"{proc.stderr[-4000:]}")
    return parse(proc.stdout)


def parse(stdout: str) -> dict:
    """The JSON line of a warm-up's output."""
    lines = [line for line in stdout.splitlines() if line.startswith("{")]
    if not lines:
        raise RuntimeError(f"the warm-up printed no JSON line:\n{stdout[-4000:]}")
    return json.loads(lines[-1])


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``python -m tests.vm.warmup [--product]``."""
    parser = argparse.ArgumentParser(prog="python -m tests.vm.warmup", description=__doc__)
    parser.add_argument("--product", action="store_true",
                        help="also import, build and step the ECU core and the plant")
    args = parser.parse_args(argv)
    print(json.dumps(run(args.product)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
