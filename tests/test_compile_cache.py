"""The compile cache: its entries, pruning by age and size, uses recorded on a hit, and a
pruned entry rebuilt with the same result (models/compile_cache.py, ``wievle cache``)."""

import os
import time

import casadi as ca
import numpy as np
import pytest

from wievle_ocp.cli import main
from wievle_ocp.models import compile_cache
from wievle_ocp.models.codegen import compiled

DAY = 86400.0


def _file(path, size, age_days, now):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x" * size)
    os.utime(path, (now - age_days * DAY, now - age_days * DAY))
    return path


@pytest.fixture
def cache(tmp_path):
    """A cache with one entry of each kind, sizes 1000..5000 bytes, ages 1..40 days."""
    now = time.time()
    _file(tmp_path / "wvctrl_aaa.so", 5000, 40.0, now)             # library, oldest
    _file(tmp_path / "wvctrl_bbb.so", 4000, 1.0, now)              # library, recent
    _file(tmp_path / "objects" / "osqp_x.o", 3000, 20.0, now)
    _file(tmp_path / "model-src" / "k1" / "wv_model.c", 1000, 10.0, now)
    _file(tmp_path / "model-src" / "k1" / "wv_model.h", 500, 10.0, now)
    _file(tmp_path / "F_jac_123.so", 2000, 5.0, now)
    stale = _file(tmp_path / "tmpabc" / "f.c", 100, 2.0, now)      # a killed build
    os.utime(stale.parent, (now - 2.0 * DAY, now - 2.0 * DAY))
    fresh = _file(tmp_path / "tmpdef" / "f.c", 100, 0.0, now)      # a build in progress
    return tmp_path, now, fresh.parent


def test_entries_are_classified_with_their_size(cache):
    root, _, _ = cache
    found = {e.path.relative_to(root).as_posix(): (e.kind, e.size_bytes)
             for e in compile_cache.entries(root)}
    assert found == {"wvctrl_aaa.so": ("library", 5000), "wvctrl_bbb.so": ("library", 4000),
                     "objects/osqp_x.o": ("object", 3000),
                     "model-src/k1": ("model code", 1500), "F_jac_123.so": ("function", 2000),
                     "tmpabc": ("unfinished", 100), "tmpdef": ("unfinished", 100)}


def test_pruning_by_age_removes_only_what_was_not_used(cache):
    root, now, fresh = cache
    selected = compile_cache.select_for_pruning(compile_cache.entries(root), now, 15.0, None)
    names = sorted(e.path.name for e in selected)
    assert names == ["osqp_x.o", "tmpabc", "wvctrl_aaa.so"]        # 40 and 20 days, stale
    assert compile_cache.remove(selected) == 5000 + 3000 + 100
    assert not (root / "wvctrl_aaa.so").exists() and (root / "wvctrl_bbb.so").exists()
    assert fresh.exists()


def test_pruning_by_size_removes_the_least_recently_used_first(cache):
    root, now, _ = cache
    # finished entries: 5000 (40 d), 3000 (20 d), 1500 (10 d), 2000 (5 d), 4000 (1 d)
    selected = compile_cache.select_for_pruning(compile_cache.entries(root), now, None, 7000)
    assert sorted(e.path.name for e in selected) == ["k1", "osqp_x.o", "tmpabc",
                                                      "wvctrl_aaa.so"]
    left = sum(e.size_bytes for e in compile_cache.entries(root)
               if e not in selected and e.kind != "unfinished")
    assert left == 6000 <= 7000


def test_a_build_in_progress_is_never_pruned(cache):
    root, now, fresh = cache
    selected = compile_cache.select_for_pruning(compile_cache.entries(root), now, 0.0, 0)
    assert fresh not in {e.path for e in selected}


def test_a_cache_hit_records_the_use_and_a_pruned_function_is_rebuilt_the_same(
        tmp_path, monkeypatch):
    monkeypatch.setenv("WIEVLE_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 2)
    f = ca.Function("cache_probe", [x], [ca.sin(x[0]) * x[1] + x[1] ** 3])
    arg = np.array([0.3, -1.7])
    first = float(compiled(f)(arg))
    (library,) = [e.path for e in compile_cache.entries(tmp_path) if e.kind == "function"]
    old = time.time() - 30 * DAY
    os.utime(library, (old, old))
    compiled(f)                                    # a hit: the use is recorded
    assert library.stat().st_mtime > old + 29 * DAY
    assert main(["cache", "--clear"]) == 0
    assert compile_cache.entries(tmp_path) == []
    again = compiled(f)                            # rebuilt from nothing
    assert library.is_file()
    assert float(again(arg)) == first == pytest.approx(np.sin(0.3) * -1.7 + (-1.7) ** 3)


@pytest.mark.parametrize("flag, value", [("--older-than", "-1"), ("--max-size", "-5")])
def test_a_negative_limit_is_one_line_and_exit_2(flag, value, capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("WIEVLE_CACHE_DIR", str(tmp_path))
    assert main(["cache", flag, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0] and ">= 0" in err[0]
