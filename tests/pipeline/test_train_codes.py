"""BoostSSC, training pairs and the Figure-9 rank evaluation (pipeline/train_codes.py)."""

import numpy as np
import pytest

from colorglove.pipeline.stages import train_codes as T
from colorglove.runtime import distance as D
from colorglove.runtime.search import BitEncoder, Searcher


@pytest.fixture(scope="module")
def small_db():
    rng = np.random.default_rng(0)
    tiny, params = T.synthetic_tiny_images(300, rng=rng)
    return tiny, D.squared_distance_transforms(tiny), params


@pytest.fixture(scope="module")
def pairs(small_db):
    tiny, dt, _ = small_db
    return T.make_training_pairs(tiny, dt, n_pairs=240, rng=np.random.default_rng(1), perturb=T.perturb_tiny)


def _levels_of(fa, fb):
    levels, level_of = T.feature_levels(fa, fb)
    lo = level_of[np.minimum(fa, fb)].T
    hi = level_of[np.maximum(fa, fb)].T
    return levels, lo, hi


def test_difference_array_scoring_equals_naive_loop():
    rng = np.random.default_rng(2)
    p = 150
    fa = rng.choice([0, 1, 2, 4, 5, 9, 25, 26, 400, 1600], size=(p, 6))  # many ties between pairs
    fb = rng.choice([0, 1, 2, 4, 5, 9, 25, 26, 400, 1600], size=(p, 6))
    fb[:20] = fa[:20]  # pairs that never split
    z = np.where(rng.random(p) < 0.4, 1.0, -1.0)
    w = rng.random(p)
    w /= w.sum()
    levels, lo, hi = _levels_of(fa, fb)
    fast = T.score_thresholds(lo, hi, w, z, len(levels))
    naive = np.stack([T.score_thresholds_naive(fa[:, f], fb[:, f], w, z, levels[:-1]) for f in range(6)])
    assert fast.shape == (6, len(levels) - 1)
    np.testing.assert_allclose(fast, naive, atol=1e-12)
    assert naive.min() < 1.0 - 1e-3  # some split beats the constant learner


@pytest.mark.slow  # seconds of computation: left out of make test-fast
def test_first_round_picks_the_best_split(pairs):
    fa, fb, z = pairs.features_a, pairs.features_b, pairs.z
    model = T.BoostSSC(n_bits=8).fit(fa, fb, z)
    levels, lo, hi = _levels_of(fa.astype(np.int64), fb.astype(np.int64))
    w = np.full(len(z), 1.0 / len(z))
    errs = T.score_thresholds(lo, hi, w, z.astype(float), len(levels))
    assert model.loss_[0] == pytest.approx(errs.min(), abs=1e-9)
    k, t = model.feature_index_[0], model.thresholds_[0]
    j = int(np.searchsorted(levels, t))
    assert errs[k, j] == pytest.approx(errs.min(), abs=1e-9)
    # the weak learner's (a, b) are the closed-form weighted means
    same = (fa[:, k] > t) == (fb[:, k] > t)
    assert model.b_[0] == pytest.approx(z[~same].mean())
    assert model.a_[0] + model.b_[0] == pytest.approx(z[same].mean())


@pytest.mark.slow  # a few seconds: keeps make test-fast under a minute
def test_training_loss_falls(pairs):
    model = T.BoostSSC(n_bits=24).fit(pairs.features_a, pairs.features_b, pairs.z)
    assert model.exp_loss_.shape == (24,) and model.loss_.shape == (24,)
    assert np.all(np.diff(model.exp_loss_) <= 1e-12)  # GentleBoost never raises the exponential loss
    assert model.exp_loss_[-1] < 0.5 * model.exp_loss_[0]
    assert np.all(model.loss_ < 1.0)


@pytest.mark.slow  # a few seconds: keeps make test-fast under a minute
def test_codes_separate_training_pairs(pairs):
    model = T.BoostSSC(n_bits=32).fit(pairs.features_a, pairs.features_b, pairs.z)
    ha = model.encoder_.bits(pairs.features_a)
    hb = model.encoder_.bits(pairs.features_b)
    ham = np.count_nonzero(ha != hb, axis=1)
    assert ham[pairs.z == 1].mean() < 0.5 * ham[pairs.z == -1].mean()


def test_fit_is_deterministic(pairs):
    args = (pairs.features_a, pairs.features_b, pairs.z)
    m1 = T.BoostSSC(n_bits=16, random_state=7, feature_subsample=500).fit(*args)
    m2 = T.BoostSSC(n_bits=16, random_state=7, feature_subsample=500).fit(*args)
    m3 = T.BoostSSC(n_bits=16, random_state=8, feature_subsample=500).fit(*args)
    np.testing.assert_array_equal(m1.feature_index_, m2.feature_index_)
    np.testing.assert_array_equal(m1.thresholds_, m2.thresholds_)
    np.testing.assert_array_equal(m1.encoder_.encode(args[0]), m2.encoder_.encode(args[0]))
    assert not np.array_equal(m1.feature_index_, m3.feature_index_)
    assert isinstance(m1.encoder_, BitEncoder) and m1.encoder_.n_bits == 16


def test_fit_validation(pairs):
    fa, fb, z = pairs.features_a, pairs.features_b, pairs.z
    with pytest.raises(T.TrainingError, match="multiple of 8"):
        T.BoostSSC(n_bits=12).fit(fa, fb, z)
    with pytest.raises(T.TrainingError, match=r"\+1/-1"):
        T.BoostSSC(n_bits=8).fit(fa, fb, np.zeros(len(z)))
    with pytest.raises(T.TrainingError, match="both positive"):
        T.BoostSSC(n_bits=8).fit(fa, fb, np.ones(len(z)))
    with pytest.raises(T.TrainingError, match="integer"):
        T.BoostSSC(n_bits=8).fit(fa + 0.5, fb, z)
    with pytest.raises(T.TrainingError, match="feature_subsample"):
        T.BoostSSC(n_bits=8, feature_subsample=0).fit(fa, fb, z)


def test_training_pairs_are_true_neighbours(small_db, pairs):
    tiny, dt, _ = small_db
    assert pairs.features_a.shape == (240, D.N_FEATURES) and pairs.features_a.dtype == np.uint16
    assert np.count_nonzero(pairs.z == 1) == 120 and set(np.unique(pairs.z)) == {-1, 1}
    np.testing.assert_array_equal(pairs.features_b, dt[pairs.idx_b].reshape(240, -1))
    neg = pairs.z == -1
    assert np.all(pairs.idx_b[neg] != pairs.source_a[neg])
    # a positive's partner is the exact nearest neighbour of its (perturbed) query over the database
    # (subset_size >= N here); the query's labels are where its DT channels are zero
    qdt = pairs.features_a.reshape(240, 10, 40, 40)
    for p in np.flatnonzero(pairs.z == 1)[:10]:
        query = np.zeros((40, 40), np.uint8)
        for c in range(10):
            query[qdt[p, c] == 0] = c + 1
        np.testing.assert_array_equal(D.squared_distance_transforms(query), qdt[p])
        assert D.bruteforce_knn(query, tiny, dt, 1)[0][0] == pairs.idx_b[p]


def test_training_pairs_without_perturbation_exclude_self(small_db):
    tiny, dt, _ = small_db
    pr = T.make_training_pairs(tiny, dt, n_pairs=40, rng=np.random.default_rng(3), subset_size=len(tiny))
    pos = np.flatnonzero(pr.z == 1)
    assert np.all(pr.idx_b[pos] != pr.source_a[pos])
    for p in pos[:8]:
        i = pr.source_a[p]
        d = D.distances_to(tiny[i], dt[i], tiny, dt)
        d[i] = np.inf
        assert d[pr.idx_b[p]] == pytest.approx(d.min())


def test_training_pairs_with_pose_shortlist(small_db):
    tiny, dt, params = small_db
    verts = np.repeat(params[:, :, None], 3, axis=2)  # any (N, V, 3) stand-in for pose vertices
    pr = T.make_training_pairs(tiny, dt, verts, n_pairs=20, rng=np.random.default_rng(4), pose_shortlist=30)
    pos = np.flatnonzero(pr.z == 1)
    pose_d = np.linalg.norm(params[pr.source_a[pos]][:, None] - params[None], axis=2)
    order = np.argsort(pose_d, axis=1)[:, :31]
    assert all(pr.idx_b[p] in order[r] for r, p in enumerate(pos))
    with pytest.raises(T.TrainingError, match="pose_vertices"):
        T.make_training_pairs(tiny, dt, verts[:5], n_pairs=4, rng=np.random.default_rng(0))


def test_perturb_tiny(small_db):
    tiny, _, _ = small_db
    a = T.perturb_tiny(tiny[0], np.random.default_rng(5))
    b = T.perturb_tiny(tiny[0], np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.uint8 and a.shape == (40, 40) and a.max() <= D.N_COLORS
    changed = [np.mean(T.perturb_tiny(t, np.random.default_rng(i)) != t) for i, t in enumerate(tiny[:20])]
    assert 0.0 < np.mean(changed) < 0.2


def test_rank_tie_rules():
    enc = BitEncoder.from_arrays(np.arange(8), np.full(8, 0.5))
    query = np.zeros((1, 40, 40), np.uint8)  # all features MISSING_SQ > 0.5: code 0xFF
    codes = np.array([[0xFF], [0xFE], [0xFD], [0xFB], [0x00]], np.uint8)  # Hamming 0, 1, 1, 1, 8
    for true, mean, pess in [(0, 1.0, 1.0), (2, 3.0, 4.0), (4, 5.0, 5.0)]:
        r_mean = T.rank_of_true_neighbour(query, (codes, enc), np.array([true]))
        r_pess = T.rank_of_true_neighbour(query, (codes, enc), np.array([true]), tie=T.TieRule.PESSIMISTIC)
        assert r_mean[0] == mean and r_pess[0] == pess
    r_ex = T.rank_of_true_neighbour(query, (codes, enc), np.array([2]), exclude=np.array([0]))
    assert r_ex[0] == 2.0


@pytest.mark.slow  # a few seconds: keeps make test-fast under a minute
def test_learned_codes_rank_true_neighbours_high(small_db, pairs):
    tiny, dt, params = small_db
    model = T.BoostSSC(n_bits=64).fit(pairs.features_a, pairs.features_b, pairs.z)
    codes = model.encoder_.encode(dt)
    searcher = Searcher(codes, tiny, dt, model.encoder_)
    rng = np.random.default_rng(6)
    src = rng.choice(len(tiny), 30, replace=False)
    queries, _ = T.synthetic_tiny_images(30, rng=rng, params=params[src], noise=0.03)
    true = T.true_neighbours(queries, tiny, dt)
    ranks = T.rank_of_true_neighbour(queries, searcher, true)
    random_enc = BitEncoder.from_arrays(rng.integers(0, D.N_FEATURES, 64), rng.uniform(0, 300, 64))
    random_ranks = T.rank_of_true_neighbour(queries, (random_enc.encode(dt), random_enc), true)
    assert ranks.shape == (30,) and np.all(ranks >= 1)
    assert np.median(ranks) < 0.05 * len(tiny)
    assert ranks.mean() < random_ranks.mean()
