"""The command line's cache of traced programs (`jaxmrac._programs`, `jax.export`): a program
loaded from disk gives the results of the traced one, bit for bit; its key changes with
everything the trace depends on; what it cannot describe (a user's plant or function) is not
cached; a damaged file is exported again."""

import dataclasses
import functools
import os
import subprocess
import sys
import textwrap

import equinox as eqx
import jax
import numpy as np
import pytest

import jaxmrac as jm
from jaxmrac import _programs


@pytest.fixture
def cache(tmp_path):
    _programs.enable(tmp_path / "programs")
    yield tmp_path / "programs"
    _programs.disable()


def _key_of(system, opts=(1, 2, ("u",), False)):
    leaves, treedef = jax.tree_util.tree_flatten((system, {}))
    static = (treedef, tuple(None if eqx.is_array(x) else x for x in leaves))
    arrays = [x for x in leaves if eqx.is_array(x)]
    leaves, in_tree = jax.tree_util.tree_flatten((arrays, None))
    return _programs._key("simulate", ((static, opts), in_tree), leaves, None)


def _batch_key(make, params):
    leaves, in_tree = jax.tree_util.tree_flatten((params,))
    return _programs._key("simulate_batch", ((make,), in_tree), leaves, None)


def test_the_key_follows_what_the_trace_depends_on(monkeypatch):
    wr = jm.scenarios.wing_rock(mu=85.0)
    k = _key_of(wr)
    assert _key_of(jm.scenarios.wing_rock(mu=85.0)) == k  # equal systems, equal keys
    assert _key_of(wr.replace(mu=80.0)) == k  # a traced value: not part of the key
    assert _key_of(wr, opts=(1, 3, ("u",), False)) != k  # a static option
    assert _key_of(jm.scenarios.wing_rock(mu=85.0, adaptive=False)) != k  # the structure
    assert _key_of(jm.scenarios.wing_rock(mu=85.0, n_substeps=2)) != k  # a static field
    assert _key_of(jm.scenarios.wing_rock(mu=85.0, n_y_taps=5)) != k  # the delay line
    f32 = jax.tree_util.tree_map(
        lambda x: x.astype(np.float32) if eqx.is_array(x) and x.dtype == np.float64 else x, wr
    )
    assert _key_of(f32) != k  # the arguments' dtypes
    # a value closed over by a make function is baked into its trace: part of the key
    from jaxmrac.sim._batch import _Call, _shared_system

    p = {"d0": np.ones(4)}
    make = lambda mu: _Call(functools.partial(_shared_system, jm.scenarios.wing_rock(mu=mu)))  # noqa: E731
    assert _batch_key(make(85.0), p) == _batch_key(make(85.0), p)
    assert _batch_key(make(85.0), p) != _batch_key(make(86.0), p)
    # the package's sources and the JAX settings
    with monkeypatch.context() as m:
        m.setattr(_programs, "_sources", lambda: "other sources")
        assert _key_of(wr) != k
    with jax.enable_x64(False):
        assert _key_of(wr) != k


class _UserPlant(jm.plants.WingRock):
    pass


def test_what_is_not_jaxmracs_is_not_cached(cache):
    wr = jm.scenarios.wing_rock(mu=85.0)
    fields = {f.name: getattr(wr.plant, f.name) for f in dataclasses.fields(wr.plant)}
    user = eqx.tree_at(lambda s: s.plant, wr, _UserPlant(**fields))
    with pytest.raises(_programs.Unkeyable, match="_UserPlant"):
        _key_of(user)
    with pytest.raises(_programs.Unkeyable, match="function"):
        _batch_key(lambda p: wr.replace(**p), {"d0": np.ones(2)})
    # simulate and simulate_batch run them as usual, uncached
    n = len(_programs._LOADED)
    a = jm.simulate(user, 0.5)
    b = jm.sim.simulate_batch(lambda p: wr.replace(**p), 0.5, params={"d0": np.ones(2)})
    assert len(_programs._LOADED) == n and not list(cache.iterdir())
    assert np.isfinite(float(a.metrics.ise)) and b.metrics.ise.shape == (2,)


SCRIPT = textwrap.dedent(
    """
    import sys, jax, numpy as np
    import jaxmrac as jm
    jm.configure_cpu(n_devices=2)  # (a batch on a mesh of two devices, and on one)
    jax.config.update("jax_enable_x64", True)
    from jaxmrac import _programs
    from jaxmrac.sim import _simulate
    if sys.argv[2] != "off":
        _programs.enable(sys.argv[1])
    traced = []
    impl = _simulate._simulate_impl
    _simulate._simulate_impl = lambda *a: traced.append(1) or impl(*a)
    wr = jm.scenarios.wing_rock(mu=85.0)
    r = jm.simulate(wr, 1.0, save_every=4)
    batched = jax.vmap(lambda m: wr.replace(mu=m))(np.array([70.0, 80.0, 85.0]))
    b = jm.sim.simulate_batch(batched, 1.0)  # (a batched system: no user function)
    one = jm.sim.simulate_batch(batched, 1.0, devices=jax.devices()[:1])
    np.savez(sys.argv[3], phi=np.asarray(r.y_r), u=np.asarray(r.u), ise=np.asarray(b.metrics.ise),
             t_div=np.asarray(b.t_diverged), ise1=np.asarray(one.metrics.ise),
             traced=len(traced), loaded=len(_programs._LOADED), devices=len(jax.devices()))
    print(_programs.MISSES)
    """
)


def test_a_program_from_disk_gives_the_traced_programs_results(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)
    folder = tmp_path / "programs"
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    out = {}
    for name in ("off", "first", "second"):
        path = tmp_path / f"{name}.npz"
        p = subprocess.run([sys.executable, str(script), str(folder), name, str(path)],
                           env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
        assert p.returncode == 0, p.stderr[-2000:]
        assert p.stdout.strip() == "[]", p.stdout  # (nothing left uncached)
        out[name] = dict(np.load(path))
        if name == "first":
            files = {f.name: f.stat().st_mtime_ns for f in folder.iterdir()}
            assert len(files) == 3  # the single run, the batch on two devices and on one
    assert int(out["off"]["devices"]) == 2
    for name in ("first", "second"):
        for k in ("phi", "u", "ise", "t_div", "ise1"):
            np.testing.assert_array_equal(out[name][k], out["off"][k], err_msg=f"{name} {k}")
    assert out["off"]["traced"] > 0 and out["first"]["traced"] > 0
    assert out["second"]["traced"] == 0  # loaded: nothing traced again
    assert int(out["second"]["loaded"]) == 3
    assert {f.name: f.stat().st_mtime_ns for f in folder.iterdir()} == files  # not rewritten


def test_a_program_with_a_prng_key_argument_is_loaded_not_exported_again(cache, monkeypatch):
    wr = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-6)
    want = jm.simulate(wr, 0.5, key=jax.random.key(1))
    (path,) = list(cache.iterdir())
    written = path.stat().st_mtime_ns
    _programs._LOADED.clear()  # (as a new process would)
    exports = []
    real = jax.export.export
    monkeypatch.setattr(jax.export, "export", lambda *a, **k: exports.append(1) or real(*a, **k))
    got = jm.simulate(wr, 0.5, key=jax.random.key(1))
    assert exports == [] and path.stat().st_mtime_ns == written
    np.testing.assert_array_equal(np.asarray(got.metrics.ise), np.asarray(want.metrics.ise))


def test_a_damaged_program_file_is_exported_again(cache):
    wr = jm.scenarios.wing_rock(mu=85.0)
    want = jm.simulate(wr, 0.5)
    (path,) = list(cache.iterdir())
    path.write_bytes(b"not a program")
    _programs._LOADED.clear()
    got = jm.simulate(wr, 0.5)
    np.testing.assert_array_equal(np.asarray(got.metrics.ise), np.asarray(want.metrics.ise))
    assert path.stat().st_size > 1000  # a program again
    # a file that holds another call's program (other arguments) is exported again too
    batched = jax.vmap(lambda m: wr.replace(mu=m))(np.array([70.0, 80.0]))
    want_b = jm.sim.simulate_batch(batched, 0.5)
    (other,) = [f for f in cache.iterdir() if f != path]
    other.write_bytes(path.read_bytes())
    _programs._LOADED.clear()
    got_b = jm.sim.simulate_batch(batched, 0.5)
    np.testing.assert_array_equal(np.asarray(got_b.metrics.ise), np.asarray(want_b.metrics.ise))
    assert other.read_bytes() != path.read_bytes()


def test_the_command_line_keeps_its_figures_programs(tmp_path):
    # `reproduce` keeps the traced programs beside the compiled ones; a second run loads them
    # and gives the same claims; JAXMRAC_NO_PROGRAM_CACHE=1 keeps the compilation cache only
    import json

    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAXMRAC_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("JAXMRAC_NO_CACHE", None)
    claims = []
    for run in ("first", "second"):
        out = tmp_path / run
        p = subprocess.run([sys.executable, "-m", "jaxmrac.cli", "reproduce", "--figure", "9",
                            "--out", str(out)], env=env, capture_output=True, text=True,
                           timeout=300)  # fmt: skip
        assert p.returncode == 0, p.stderr[-2000:]
        doc = json.loads((out / "claims.json").read_text())
        claims.append([(c["claim"], c["value"]) for f in doc["figures"].values()
                       for c in f["claims"]])  # fmt: skip
        programs = sorted((tmp_path / "cache" / "programs").iterdir())
        assert len(programs) == 3  # two single runs and the kappa x mu batch
    assert claims[0] == claims[1] and claims[0]
    env["JAXMRAC_NO_PROGRAM_CACHE"] = "1"
    env["JAXMRAC_CACHE_DIR"] = str(tmp_path / "cache2")
    p = subprocess.run([sys.executable, "-m", "jaxmrac.cli", "reproduce", "--figure", "9",
                        "--out", str(tmp_path / "third")], env=env, capture_output=True,
                       text=True, timeout=300)  # fmt: skip
    assert p.returncode == 0 and not (tmp_path / "cache2" / "programs").exists()


def test_the_montecarlo_command_keeps_its_chunk_runners_program(tmp_path):
    # `jaxmrac montecarlo` keeps the traced program of its chunk runner (on the mesh of every
    # core's device); a second run loads it and writes the same study
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAXMRAC_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("JAXMRAC_NO_CACHE", None)
    studies, listed = [], []
    for run in ("first", "second"):
        store = tmp_path / run
        p = subprocess.run([sys.executable, "-m", "jaxmrac.cli", "montecarlo", "wing_rock",
                            "--set", "mu=85.0", "--n", "40", "--sample", "d0=uniform(0.7, 1.3)",
                            "--t-final", "0.5", "--chunk-size", "16", "--no-progress",
                            "--store", str(store)], env=env, capture_output=True, text=True,
                           timeout=300)  # fmt: skip
        assert p.returncode == 0, p.stderr[-2000:]
        studies.append(jm.montecarlo.open_study(store))
        listed.append(
            {f.name: f.stat().st_mtime_ns for f in (tmp_path / "cache" / "programs").iterdir()}
        )
    assert len(listed[0]) == 1 and listed[1] == listed[0]  # loaded, not exported again
    for k, v in studies[0].metrics.items():
        np.testing.assert_array_equal(studies[1].metrics[k], v, err_msg=k)


def test_descriptions_tell_values_apart_and_refuse_the_unknown():
    import hashlib

    def d(x):
        h = hashlib.sha256()
        _programs._describe(x, h)
        return h.hexdigest()

    assert d(frozenset({1, 2, 3})) == d(frozenset({3, 2, 1}))  # (a set literal's constant)
    assert d(frozenset({1, 2})) != d(frozenset({1, 3}))
    assert d((1, 2.0)) != d((1, 2)) and d([1]) != d((1,))  # types count
    assert d(np.arange(3.0)) != d(np.arange(3.0).astype(np.float32))
    assert d(np.arange(3.0)) != d(np.array([0.0, 1.0, 2.0 + 1e-12]))  # every bit
    assert d(jax.random.key(0)) != d(jax.random.key(1))

    class Gain(float):  # (a subclass may trace differently from its repr)
        pass

    class Partial(functools.partial):
        pass

    class Wrapper:  # (functools.update_wrapper: __wrapped__ is jaxmrac's, the call is not)
        def __init__(self):
            functools.update_wrapper(self, jm.scenarios.wing_rock)

        def __call__(self, p):
            return p

    unknown = (object(), lambda x: x, {1: object()}, Gain(1.0), Partial(jm.scenarios.wing_rock),
               Wrapper(), {"a": 1}.get, np.ones(2).__mul__)  # fmt: skip
    for u in unknown:
        with pytest.raises(_programs.Unkeyable):
            d(u)
    assert d(np.sin) != d(np.cos) and d(jax.numpy.sin) != d(jax.numpy.cos)  # libraries by name
