"""coinvision.jit: the cache fallbacks (a run never fails for an unwritable cache) and the
warm-up that the batch runs before forking its workers."""

from __future__ import annotations

import gc
import json
import logging
import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest

from coinvision import jit

ROOT = Path(__file__).resolve().parent.parent
needs_jit = pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1",
                               reason="the compiled dispatchers (NUMBA_DISABLE_JIT=1 is set)")


def _add(x, y):  # numba-compatible; compiled by the tests below
    return x + y


def _compile_without_writable_cache(real):
    """jit's compile step as numba behaves where no cache folder is writable unless
    ``CACHE_DIR`` is set (the RuntimeError numba raises when a cached kernel is made without
    a cache locator)."""
    def fake(fn, opts):
        if opts.get("cache") and not numba.config.CACHE_DIR:
            raise RuntimeError("cannot cache function: no locator available")
        return real(fn, opts)
    return fake


def test_kernel_falls_back_to_a_private_temporary_cache(monkeypatch, tmp_path: Path):
    monkeypatch.setattr(jit, "_compile", _compile_without_writable_cache(jit._compile))
    monkeypatch.setattr(jit.tempfile, "gettempdir", lambda: str(tmp_path))
    before = numba.config.CACHE_DIR
    k = jit.kernel(_add)
    assert k(1.5, 2.0) == 3.5
    assert numba.config.CACHE_DIR == before  # restored: other numba users are not affected
    folder = tmp_path / f"coinvision-numba-cache-{os.getuid()}"
    assert folder.is_dir()
    assert stat.S_IMODE(folder.stat().st_mode) & 0o077 == 0  # this user's only
    assert any(folder.rglob("*.nbi"))  # the kernel was cached there


def test_kernel_compiles_uncached_with_one_warning_when_nothing_is_writable(monkeypatch,
                                                                            caplog):
    monkeypatch.setattr(jit, "_compile", _compile_without_writable_cache(jit._compile))
    monkeypatch.setattr(jit, "fallback_cache_dir", lambda: None)
    monkeypatch.setattr(jit, "_uncached_warned", False)
    with caplog.at_level(logging.WARNING, logger="coinvision.jit"):
        k1 = jit.kernel(_add)
        k2 = jit.kernel(lambda x: x * 2.0)
        # numba's njit runs at a kernel's first call (coinvision.jit's module docstring)
        assert k1(1.0, 2.0) == 3.0 and k2(2.0) == 4.0
    warnings = [r for r in caplog.records if "NUMBA_CACHE_DIR" in r.getMessage()]
    assert len(warnings) == 1


def test_fallback_cache_dir_refuses_a_folder_others_can_write(monkeypatch, tmp_path: Path):
    monkeypatch.setattr(jit.tempfile, "gettempdir", lambda: str(tmp_path))
    folder = tmp_path / f"coinvision-numba-cache-{os.getuid()}"
    folder.mkdir()
    folder.chmod(0o777)
    assert jit.fallback_cache_dir() is None
    folder.chmod(0o700)
    assert jit.fallback_cache_dir() == str(folder)


@needs_jit
def test_warm_up_loads_the_kernels_that_declared_an_example_call(monkeypatch):
    monkeypatch.setattr(jit, "WARM_CALLS", [])
    k = jit.kernel(lambda x: x.sum(), warm=lambda k: k(np.zeros(2)), cache=False)
    cold = jit.kernel(lambda x: x.sum() + 1.0, cache=False)
    assert not k.signatures and not cold.signatures  # numba compiles on the first call
    assert jit.warm_up() >= 0.0
    assert len(k.signatures) == 1  # loaded (compiled here: cache off in this test)
    assert not cold.signatures  # no example call: left for its first use
    assert k(np.ones(3)) == 3.0


def test_fallback_cache_dir_is_none_where_no_temporary_directory_is_usable(monkeypatch):
    def none_usable() -> str:
        raise FileNotFoundError("No usable temporary directory found")
    monkeypatch.setattr(jit.tempfile, "gettempdir", none_usable)
    assert jit.fallback_cache_dir() is None


def test_warm_up_does_nothing_when_no_module_made_a_kernel(monkeypatch):
    calls = []
    monkeypatch.setattr(jit, "WARM_CALLS", [lambda: calls.append(1)])
    monkeypatch.setattr(jit, "made", 0)
    assert jit.warm_up() == 0.0
    assert calls == []


@needs_jit
def test_the_batch_loads_the_kernels_before_forking_its_workers():
    """engine.preload (the fork path) runs jit.warm_up once, single-threaded: what the
    workers forked afterwards inherit."""
    script = textwrap.dedent("""
        import json, sys
        from coinvision import jit
        calls = []
        jit.kernel(lambda x: x + 1.0, cache=False)  # a module made a kernel
        jit.WARM_CALLS.append(lambda: calls.append(1))
        from coinvision.batch import engine
        engine.preload()
        engine.preload()
        print(json.dumps({"first": len(jit._first.signatures), "calls": len(calls),
                          "threads": engine.thread_count(),
                          "method": engine.choose_start_method()}))
    """)
    # BLAS single-threaded from the start: this script imports numpy (with jit) before
    # preload, which the command does not
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["first"] == 1  # numba's compiler is set up in the parent
    assert info["calls"] == 1  # once per process
    if info["threads"] is not None:
        assert info["threads"] == 1
        assert info["method"] == "fork"


def test_the_batch_imports_no_numba_when_no_pipeline_module_makes_a_kernel():
    script = textwrap.dedent("""
        import json, sys
        from coinvision.batch import engine
        engine.preload(("numpy",))
        print(json.dumps(sorted(m for m in ("numba", "coinvision.jit") if m in sys.modules)))
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == []


@needs_jit
def test_kernel_options_are_the_projects():
    assert jit.KERNEL_OPTIONS == {"cache": True, "nogil": True, "fastmath": False}
    assert jit._first.targetoptions.get("nogil") is True


def test_importing_the_pipeline_imports_no_numba_until_a_kernel_is_called():
    """numba is imported at a kernel's first call, not when a module defines one."""
    script = textwrap.dedent("""
        import json, sys
        import numpy as np
        import coinvision.pipeline, coinvision.measure.levels as levels
        before = "numba" in sys.modules
        # the pipeline's argument types (a crop, a mask, a float32 histogram)
        img = np.full((3, 8), 7, np.uint8)[:, ::2]
        counts = levels._masked_hist(img, np.ones((3, 4), np.uint8), np.zeros(256, np.float32))
        print(json.dumps([before, "numba" in sys.modules, int(counts)]))
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    before, after, count = json.loads(proc.stdout)
    assert before is False
    assert count == 12  # the kernel ran (compiled, or as Python under NUMBA_DISABLE_JIT=1)
    if os.environ.get("NUMBA_DISABLE_JIT") != "1":
        assert after is True


@needs_jit
def test_a_kernel_calling_a_kernel_of_its_module_compiles_against_its_dispatcher():
    namespace = {"__name__": "fake_module"}
    exec("def outer(x):\n    return 2.0 * inner(x)\n\ndef inner(x):\n    return x + 1.0\n",
         namespace)
    outer = jit.Kernel(namespace["outer"], {**jit.KERNEL_OPTIONS, "cache": False})
    inner = jit.Kernel(namespace["inner"], {**jit.KERNEL_OPTIONS, "cache": False})
    namespace["outer"], namespace["inner"] = outer, inner
    assert repr(outer).endswith("(not made yet)>")
    assert outer(1.5) == 5.0  # compiled: numba could not type a call of a Kernel object
    # both made at the first call, the module's names rebound to the dispatchers
    assert isinstance(namespace["inner"], numba.core.registry.CPUDispatcher)
    assert namespace["outer"] is outer.dispatcher and namespace["inner"] is inner.dispatcher
    assert inner(1.0) == 2.0 and len(outer.signatures) == 1
    assert outer.py_func is outer.__wrapped__ and outer.__name__ == "outer"


@needs_jit
def test_numba_sets_up_without_importing_scipy_linalg_and_blas_still_works():
    """set_up keeps numba's BLAS check from importing scipy.linalg (≈ 0.3 s a process);
    a kernel calling np.dot compiled afterwards still finds scipy's BLAS."""
    script = textwrap.dedent("""
        import json, sys
        import numpy as np
        from coinvision import jit
        k = jit.kernel(lambda x: x.sum() * 2.0, cache=False)
        value = k(np.ones(3))
        before = "scipy.linalg" in sys.modules
        blocked = sys.modules.get("scipy.linalg.cython_blas", "absent")
        dot = jit.kernel(lambda a, b: np.dot(a, b), cache=False)
        a = np.arange(6.0).reshape(2, 3)
        print(json.dumps([value, before, blocked is None, dot(a, a.T).tolist(),
                          (a @ a.T).tolist()]))
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    value, linalg_before, still_blocked, dot, ref = json.loads(proc.stdout)
    assert value == 6.0
    assert linalg_before is False and still_blocked is False
    assert dot == ref  # exact: small integers in float64


def test_declined_fails_imports_in_its_thread_only():
    """``declined``: the thread's import fails (the first missing package of a dotted name),
    another thread's works, and after the block the thread's works too."""
    script = textwrap.dedent("""
        import json, sys, threading
        import xml
        from coinvision import jit
        assert "colorsys" not in sys.modules and "xml.dom" not in sys.modules
        got = []
        with jit.declined("colorsys", "xml.dom.minidom", "json"):
            for name in ("colorsys", "xml.dom.minidom"):
                try:
                    __import__(name)
                    got.append("imported")
                except ModuleNotFoundError as exc:
                    got.append(exc.name)
            import json as again              # already imported: usable
            other = []
            t = threading.Thread(target=lambda: other.append(__import__("colorsys").__name__))
            t.start(); t.join()
            inside = [n for n in ("colorsys", "xml.dom") if n in sys.modules]
        import xml.dom.minidom
        left = [type(f).__name__ for f in sys.meta_path if type(f).__name__ == "_Declined"]
        print(json.dumps([got, again is json, other, inside, left]))
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    got, usable, other, inside, left = json.loads(proc.stdout)
    assert got == ["colorsys", "xml.dom"] and usable
    assert other == ["colorsys"] and inside == ["colorsys"] and left == []


@needs_jit
@pytest.mark.parametrize("config_file", [False, True])
def test_numba_imported_without_scipy_and_yaml_unless_its_config_file(tmp_path, config_file):
    """numba's import checks scipy's version and imports yaml for a .numba_config.yaml in the
    working directory: set_up declines both (scipy still imports afterwards, in any
    thread); where that file exists yaml is imported and numba reads it."""
    if config_file:
        (tmp_path / ".numba_config.yaml").write_text("disable_performance_warnings: 1\n")
    script = textwrap.dedent("""
        import json, sys
        import numpy as np
        from coinvision import jit
        jit.set_up()
        import numba
        state = ["scipy" in sys.modules, "yaml" in sys.modules,
                 numba.config.DISABLE_PERFORMANCE_WARNINGS]
        import scipy.special
        print(json.dumps(state + [float(scipy.special.gamma(5.0))]))
    """)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_PERFORMANCE_WARNINGS"}
    env["PYTHONPATH"] = str(ROOT)
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    scipy_before, yaml_imported, perf_off, gamma5 = json.loads(proc.stdout)
    assert scipy_before is False and gamma5 == 24.0
    assert yaml_imported is config_file and perf_off == (1 if config_file else 0)


def _run(script: str, env: dict[str, str] | None = None) -> list:
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, **(env or {})})
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


_BACKGROUND = """
    import gc, json, sys, threading
    import numpy as np
    from coinvision import jit
    k = jit.kernel(lambda x: x.sum() * 2.0, cache=False)
    started = jit.set_up_in_background()
    again = jit.set_up_in_background()  # once a process
    value = k(np.ones(3))  # waits for the thread
    threads = [t.name for t in threading.enumerate() if t.name == "coinvision-numba-set-up"]
    print(json.dumps([started, again, value, "numba" in sys.modules, jit._set_up_done,
                      threads, gc.isenabled(), gc.get_freeze_count() > 1000,
                      jit.set_up_in_background()]))
"""


@pytest.mark.parametrize("disable_jit", ["0", "1"])
def test_numba_sets_up_in_a_background_thread_and_the_first_kernel_waits_for_it(
        disable_jit):
    """Also under NUMBA_DISABLE_JIT=1 (the thread then only imports numba)."""
    started, again, value, imported, done, threads, gc_on, frozen, later = _run(
        _BACKGROUND, {"NUMBA_DISABLE_JIT": disable_jit})
    assert started is True and again is False and later is False
    assert value == 6.0 and imported and done
    assert threads == []  # finished (joined by the first kernel call)
    assert gc_on is True  # the collector, paused during the set-up, runs again
    assert frozen is True  # numba's objects out of the collected generations


def test_an_error_in_the_background_set_up_is_raised_at_the_first_kernel_call():
    script = """
        import json, sys
        import numpy as np
        sys.modules["numba"] = None  # numba's import fails (ImportError) in the thread
        from coinvision import jit
        k = jit.kernel(lambda x: x.sum(), cache=False)
        assert jit.set_up_in_background()
        out = []
        for _ in range(2):  # the thread's error, then the same error made again here
            try:
                k(np.ones(2))
            except ImportError as exc:
                out.append([type(exc).__name__, "numba" in str(exc),
                            any(f.name == "_set_up_thread" for f in
                                __import__("traceback").extract_tb(exc.__traceback__))])
        print(json.dumps(out))
    """
    first, second = _run(script)
    assert first == ["ModuleNotFoundError", True, True]  # the thread's own exception
    assert second == ["ModuleNotFoundError", True, False]  # raised in this thread's own set-up


def test_a_collector_the_caller_disabled_is_left_disabled():
    script = """
        import gc, json
        import numpy as np
        from coinvision import jit
        gc.disable()
        jit.set_up()
        print(json.dumps([gc.isenabled(), gc.get_freeze_count()]))
    """
    assert _run(script) == [False, 0]


def test_the_collector_paused_for_imports_runs_again_after_them():
    from coinvision.jit import collector_paused

    assert gc.isenabled()
    before = gc.get_freeze_count()
    with collector_paused():
        assert not gc.isenabled()
        made = [[] for _ in range(100)]
    assert gc.isenabled()
    assert gc.get_freeze_count() >= before + len(made)  # what was alive, frozen
    gc.unfreeze()  # (this test process goes on)
    gc.disable()
    try:
        with collector_paused():
            pass
        assert not gc.isenabled()  # the caller's choice kept
    finally:
        gc.enable()
