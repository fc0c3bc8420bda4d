"""The compiled kernels' cache: it follows every file the kernel's code comes from, not only the kernel's own."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

STAGE = """
from quadsitl.compiled import stage

OFFSET = {offset}


@stage
def shifted(x):
    return x + OFFSET
"""

KERNEL = """
import json
import numpy as np
from quadsitl.compiled import kernel
import stage_module


@kernel()
def run(a):
    return stage_module.shifted(a[0])


value = run(np.ones(1))
print(json.dumps({"value": value, "cache_hits": sum(run.stats.cache_hits.values())}))
"""


def test_a_change_in_a_stage_file_recompiles_the_kernel(tmp_path):
    """numba keys cache=True on the jitted function's own file: a kernel whose stage function lives in another file
    would keep the old code. quadsitl.compiled.kernel keys it on the stage files too."""
    (tmp_path / "kernel_module.py").write_text(KERNEL)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": os.pathsep.join([str(tmp_path), str(Path(__file__).resolve().parents[1])])}
    env.pop("NUMBA_DISABLE_JIT", None)

    def run(offset):
        if offset is not None:
            (tmp_path / "stage_module.py").write_text(STAGE.format(offset=offset))
        proc = subprocess.run([sys.executable, str(tmp_path / "kernel_module.py")], capture_output=True, text=True,
                              timeout=120, env=env)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)

    assert run(1.0) == {"value": 2.0, "cache_hits": 0}  # compiled, cached
    assert run(None) == {"value": 2.0, "cache_hits": 1}  # nothing changed: loaded
    assert run(10.0) == {"value": 11.0, "cache_hits": 0}  # the stage file changed: compiled again


def test_the_plant_kernel_depends_on_every_stage_and_constant_file():
    import sitl.step

    cache = getattr(sitl.step.frame, "_cache", None)
    if cache is None:
        pytest.skip("NUMBA_DISABLE_JIT: nothing is compiled")
    root = Path(__file__).resolve().parents[1]
    names = ["sitl/battery.py", "sitl/electrics.py", "sitl/rotor.py", "sitl/environment.py", "sitl/body.py",
             "sitl/state.py", "sitl/step.py", "sitl/sensors/base.py", "sitl/sensors/imu.py", "sitl/sensors/mag.py",
             "sitl/sensors/baro.py", "sitl/sensors/suite.py", "quadsitl/atmosphere.py"]
    assert {str(root / n) for n in names} <= cache.files


def test_the_plant_kernel_compiles_for_one_signature():
    """Plant.step (still air or a wind), the sensors' frame stepper and sample_plant all call sitl.step.frame with
    the same argument types: one compiled version, one compile on a cold start."""
    import numpy as np

    import sitl.step
    from quadsitl.geodesy import DEFAULT_HOME
    from sitl.airframe import load_airframe
    from sitl.sensors import SensorSuite
    from sitl.vehicle import Plant

    if not hasattr(sitl.step.frame, "signatures"):
        pytest.skip("NUMBA_DISABLE_JIT: nothing is compiled")
    airframe = load_airframe("default")
    plant = Plant(airframe)
    plant.step(3)
    plant.step(np.int64(2), wind_ned=np.array([1.0, 2.0, 0.0]))
    suite = SensorSuite(airframe.sensors, DEFAULT_HOME, np.random.default_rng(0))
    suite.sample_plant(0, plant)
    suite.frame_stepper(plant, 4)(np.zeros(3), 4000)
    assert len(sitl.step.frame.signatures) == 1, sitl.step.frame.signatures


INDEX = """
import json, sys
from autopilot.control import cascade
from autopilot.estimator import complementary

kernels = {"predict": complementary.predict, "cascade_update": cascade.cascade_update}
if sys.argv[1] == "write":  # an index as a compile leaves it, stamped with the source it was compiled from
    for k in kernels.values():
        k._cache._cache_file._save_index({"compiled": "from this source"})
# numba's own check: the index is loaded only while the stamp it was written with is the source's stamp now
print(json.dumps({name: k._cache._cache_file._load_index() != {} for name, k in kernels.items()}))
"""


def test_the_autopilot_kernels_cache_follows_the_shared_rotations(tmp_path):
    """The estimator's and the cascade's kernels compile in quadsitl.rotations' stages: a change there invalidates
    their cached code, a change in a shared file they do not use does not (numba's index and stamp, no compile)."""
    import shutil

    root = Path(__file__).resolve().parents[1]
    for package in ("autopilot", "quadsitl"):
        shutil.copytree(root / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "index.py").write_text(INDEX)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(tmp_path)}
    env.pop("NUMBA_DISABLE_JIT", None)

    def valid(step):
        proc = subprocess.run([sys.executable, str(tmp_path / "index.py"), step], capture_output=True, text=True,
                              timeout=120, env=env, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)

    both = {"predict": True, "cascade_update": True}
    assert valid("write") == both
    assert valid("read") == both  # nothing changed: loaded
    with open(tmp_path / "quadsitl" / "geodesy.py", "a") as f:
        f.write("\n# a change in a file neither kernel uses\n")
    assert valid("read") == both
    with open(tmp_path / "quadsitl" / "rotations.py", "a") as f:
        f.write("\n# a change in the rotations both kernels compile in\n")
    assert valid("read") == {"predict": False, "cascade_update": False}


def test_each_kernel_follows_its_own_files_whatever_was_imported_first():
    """The plant's kernel does not depend on the autopilot's files nor the autopilot's on the plant's, even in one
    process that imported both: the plant and autopilot processes then share the caches pytest wrote."""
    from autopilot.control import cascade
    from autopilot.estimator import complementary
    import sitl.step

    if getattr(cascade.cascade_update, "_cache", None) is None:
        pytest.skip("NUMBA_DISABLE_JIT: nothing is compiled")
    root = Path(__file__).resolve().parents[1]

    def files(k):
        return {str(Path(f).relative_to(root)) for f in k._cache.files}

    assert files(cascade.cascade_update) == {"autopilot/control/cascade.py", "autopilot/control/mixer.py",
                                             "autopilot/control/pid.py", "quadsitl/rotations.py"}
    assert files(complementary.predict) == {"autopilot/estimator/complementary.py", "quadsitl/rotations.py"}
    assert not any(f.startswith("autopilot/") for f in files(sitl.step.frame))
