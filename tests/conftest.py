"""Shared fixtures: the two example plants and, once per session, their certified syntheses."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # MuJoCo picks its GL backend at first import: before any test module

import atexit  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import tempfile  # noqa: E402

# One cache for the whole session, outside the checkout: a synthesis or an analysis LMI that one
# test solved is served to the next (re-checked, never trusted: lpvctrl/synth/cache.py,
# lpvctrl/lmi/witness.py), also to the commands the tests start as processes, and nothing is left
# in renders/. A user's own LPVCTRL_CACHE_DIR is not touched.
if "LPVCTRL_CACHE_DIR" not in os.environ:
    _session_cache = tempfile.mkdtemp(prefix="lpvctrl-test-cache-")
    os.environ["LPVCTRL_CACHE_DIR"] = _session_cache
    atexit.register(shutil.rmtree, _session_cache, True)

# One folder per session (made by the first process, pytest-xdist's workers inherit it) where a
# session fixture's result is kept once computed, so that the two workers of the README's
# `-n 2` run share each distinct synthesis instead of solving it twice (see `session_memo`). It is
# this session's own folder, never a user's cache, and is removed at the end.
if "LPVCTRL_TEST_SESSION_DIR" not in os.environ:
    _session_memo_dir = tempfile.mkdtemp(prefix="lpvctrl-test-session-")
    os.environ["LPVCTRL_TEST_SESSION_DIR"] = _session_memo_dir
    atexit.register(shutil.rmtree, _session_memo_dir, True)

# A suite started as a background job of a non-interactive shell (`bash -c '... &'`, nohup) inherits
# SIGINT ignored, and so would every command a test starts: the Ctrl-C tests would then signal a
# process that cannot hear it. Ctrl-C reaches a user's command at its default disposition; give
# the suite (and through exec its children) that disposition.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import pickle  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

import lpvctrl  # noqa: E402
from lpvctrl.synth import synthesize  # noqa: E402


#: the files that take the longest (measured with --durations=0 in the README's `-n 2 --dist loadfile`
#: run), in the order they are handed out: the two workers start on the two session syntheses at once
#: (test_analysis_options needs synth_unicycle first, test_hardening_inputs synth_vtol first), then
#: take the long files before the many short ones, so that neither ends with a long file while the
#: other is idle. Only an order: a file missing here runs after these (tests/test_layout.py checks
#: that each name exists).
LONGEST_FIRST = (
    "test_analysis_options.py", "test_hardening_inputs.py", "test_envs.py", "test_netsim.py",
    "test_campaign_falsify.py", "test_wirtinger.py", "test_cli.py", "test_fast_certificate.py", "test_own_plant.py",
    "test_sim_closedloop.py", "test_synthesis.py", "test_campaign.py", "test_sim_diffdrive.py",
    "test_netsim_profiles.py", "test_diffdrive_twin.py",
)


def pytest_configure(config):
    # pytest-xdist hands out whole files (--dist loadfile), by default the files with the most
    # tests first, whatever their duration; keep the collection order set below instead
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(config, items):
    """LONGEST_FIRST's files first, in its order; the others after, those with the most tests first
    (xdist's own order); within a file, the file's order."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    count: dict[str, int] = {}
    for it in items:
        count[it.path.name] = count.get(it.path.name, 0) + 1
    items.sort(key=lambda it: (rank.get(it.path.name, len(rank)), -count[it.path.name], it.path.name))


def session_memo(key: str, compute):
    """compute() once per test session, across pytest-xdist's worker processes: the first worker to
    ask computes it under a file lock and pickles it into the session folder; the others wait and
    read it. Only for values this session computed itself (the folder is made by this session)."""
    from filelock import FileLock

    folder = Path(os.environ["LPVCTRL_TEST_SESSION_DIR"])
    path = folder / f"{key}.pkl"
    with FileLock(str(path) + ".lock"):
        if path.exists():
            return pickle.loads(path.read_bytes())
        value = compute()
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps(value))
        tmp.replace(path)
        return value


#: a one-state plant of the examples' structure for property and plumbing tests (tests/data/)
TOY = os.path.join(os.path.dirname(__file__), "data", "toy_scalar.toml")


@pytest.fixture(scope="session")
def toy():
    return lpvctrl.load_plant(TOY)


@pytest.fixture(scope="session")
def synth_toy(toy):
    return session_memo("synth_toy", lambda: synthesize(toy, mode="vertex"))


#: the same plant with a long delay (tau up to 0.7 s): its certificate depends on the functional
TOY_DELAY = os.path.join(os.path.dirname(__file__), "data", "toy_delay.toml")


@pytest.fixture(scope="session")
def toy_delay():
    return lpvctrl.load_plant(TOY_DELAY)


@pytest.fixture(scope="session")
def synth_toy_delay(toy_delay):
    return session_memo("synth_toy_delay", lambda: synthesize(toy_delay, mode="vertex"))


@pytest.fixture(scope="session")
def unicycle():
    return lpvctrl.load_plant("unicycle")


@pytest.fixture(scope="session")
def vtol():
    return lpvctrl.load_plant("vtol")


@pytest.fixture(scope="session")
def synth_unicycle(unicycle):
    return session_memo("synth_unicycle", lambda: synthesize(unicycle, mode="vertex"))


@pytest.fixture(scope="session")
def synth_vtol(vtol):
    return session_memo("synth_vtol", lambda: synthesize(vtol, mode="vertex"))


@pytest.fixture(scope="session")
def client():
    """One local Dask cluster (one worker process, one thread) for the whole session."""
    pytest.importorskip("dask.distributed")
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()
