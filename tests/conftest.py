"""Shared, module-scoped jitted functions: MJX compiles slowly on CPU, so compile once."""

import os
import sys
from importlib import metadata
from pathlib import Path

import pytest

# Before JAX starts (here and in the subprocess tests, which inherit it): the tests step tiny
# batches, so compiling dominates. XLA's CPU backend compiles the MJX programs faster without
# LLVM's expensive passes (g1_push_cart's step: 38 s -> 25 s on the 2-core CPU) and without
# its new fusion emitters (g1_flat's reset 9.5 s -> 4.8 s, step 26 s -> 18 s; g1_open_door's
# reset 15.7 s -> 7.7 s), at some cost in run time that tiny batches never pay back (g1_flat's
# step at 2 envs: 6.3 ms -> 9.3 ms). The whole suite: 22.5 -> 15.1 min in the working tree.
# Results agree up to float rounding (every test and golden value passes with and without);
# train.py and eval.py keep XLA's defaults. jaxlib 0.11.2 no longer knows the fusion-emitter
# flag (XLA stops at an unknown flag), so it is passed to older jaxlibs only.
_FLAGS = ["--xla_backend_optimization_level=0", "--xla_llvm_disable_expensive_passes=true"]
if tuple(int(p) for p in metadata.version("jaxlib").split(".")[:2]) < (0, 11):
    _FLAGS.append("--xla_cpu_use_fusion_emitters=false")
os.environ["XLA_FLAGS"] = " ".join(filter(None, [os.environ.get("XLA_FLAGS", ""), *_FLAGS]))

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import envs  # noqa: E402,F401  (registers every task definition)


@pytest.fixture(scope="session")
def flat_env():
    import envs  # noqa: F401  (registers the tasks)
    from brax import envs as brax_envs

    return brax_envs.get_environment("h1_flat")


@pytest.fixture(scope="session")
def jit_env(flat_env):
    import jax

    return jax.jit(jax.vmap(flat_env.reset)), jax.jit(jax.vmap(flat_env.step))


@pytest.fixture(scope="session", autouse=True)
def compilation_cache(tmp_path_factory):
    """A persistent XLA cache for this session only (empty at the start): a test that
    compiles a program an earlier test already compiled (a resume, a rerun of the same tiny
    config) loads it instead, as train.py does between runs."""
    import os

    from jaxloco.running import experiment

    path = tmp_path_factory.mktemp("xla_cache")
    os.environ["JAXLOCO_COMPILATION_CACHE"] = str(path)  # inherited by subprocess tests
    experiment.enable_compilation_cache()
    return path


# Test files that build the same programs run in one worker process, which then builds and
# compiles each once (``experiment.run`` reuses a program across runs in a process):
# test_faults runs test_train's TINY config. Every other file is its own group, so
# ``--dist loadgroup`` (Makefile) hands out files as ``--dist loadfile`` would.
SAME_WORKER = {"test_faults.py": "test_train.py"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.path.name
        item.add_marker(pytest.mark.xdist_group(SAME_WORKER.get(name, name)))
