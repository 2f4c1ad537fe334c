"""Binary codes of tiny images and the nearest-neighbour search (docs/method.md section 6).

Bit ``n`` of an image's code is ``D(r)[k_n] > T_n``: one component of the
flattened squared distance transform (``colorglove.runtime.distance``, 16,000 features,
pixels^2) against a learned threshold.  Codes are packed the way faiss reads
binary vectors: bit ``n`` is bit ``n % 8`` (least significant first) of byte
``n // 8``, so ``(N, B // 8)`` uint8 rows go straight into
``faiss.IndexBinaryFlat``.

Search: Hamming top-``shortlist``, then an exact re-rank of the shortlist with the tiny-image
distance, k best returned.  Two implementations with identical results:

* ``FastSearcher`` (the tracker's): a compiled popcount scan with a histogram select
  (``colorglove.runtime.hamming``) and the re-rank from every entry's glove-pixel runs
  (``colorglove.runtime.rerank``, ``rerank.h5``, some 30 MB at 100,000 entries).
* ``Searcher`` (the reference, and the builder's): faiss ``IndexBinaryFlat`` (exact, one thread)
  and the re-rank against the stored distance transforms (``features.h5``, 1.6 GB at 100,000).

Both shortlist the ``shortlist`` smallest by (Hamming distance, index) and sort the re-ranked
candidates by (distance, index), so the same set is re-ranked and the same neighbours come out.
"""

from __future__ import annotations

import numpy as np

from colorglove.runtime.code_index import CodeIndex
from colorglove.runtime.config import SCHEMA
from colorglove.runtime.distance import (
    N_COLORS,
    N_FEATURES,
    TINY_SIZE,
    TinyImageError,
    bruteforce_knn,
    check_tiny,
    distances_to,
    squared_distance_transforms,
)
from colorglove.runtime.errors import ColorgloveError, InputError
from colorglove.runtime.hamming import ColumnCodes, pack_words
from colorglove.runtime.rerank import RerankStore

DEFAULT_K = SCHEMA["search"]["k"].default  # neighbours blended per frame (docs/method.md section 5)
DEFAULT_SHORTLIST = SCHEMA["search"]["shortlist"].default  # Hamming neighbours re-ranked exactly (docs/method.md section 6)


class NotFittedError(ColorgloveError, ValueError):
    """An encoder was used before its bits were set."""


class SearchError(InputError):
    """Inconsistent codes, images, distance transforms or search arguments."""


class BitEncoder:
    """Thresholded-feature binary encoder, ``bit n = features[:, k_n] > T_n``.

    Parameters (keyword-only, stored as given):
        n_features: length of the feature vector, 16,000 = 10 * 40 * 40.

    Learned attributes (set by ``set_bits``, usually by ``BoostSSC.fit``):
        feature_index_: ``(B,)`` int64 indices into the flattened
            ``(10, 40, 40)`` feature vector (channel, y, x).
        thresholds_: ``(B,)`` float32 thresholds, pixels^2.
    """

    def __init__(self, *, n_features: int = N_FEATURES):
        self.n_features = n_features

    @classmethod
    def from_arrays(cls, feature_index, thresholds, *, n_features: int = N_FEATURES) -> BitEncoder:
        """An encoder with the given bits (e.g. as read back from an artifact)."""
        return cls(n_features=n_features).set_bits(feature_index, thresholds)

    def set_bits(self, feature_index, thresholds) -> BitEncoder:
        """Validate and store the bits; B = len(feature_index) must be a positive multiple of 8."""
        fi = np.asarray(feature_index)
        th = np.asarray(thresholds)
        if fi.ndim != 1 or th.shape != fi.shape:
            raise SearchError(
                f"feature_index {fi.shape} and thresholds {th.shape} must be equal-length 1-D arrays"
            )
        if fi.size == 0 or fi.size % 8:
            raise SearchError(f"the number of bits must be a positive multiple of 8, got {fi.size}")
        if not np.issubdtype(fi.dtype, np.integer):
            raise SearchError(f"feature_index must be integers, got dtype {fi.dtype}")
        if fi.min() < 0 or fi.max() >= self.n_features:
            raise SearchError(
                f"feature_index must be in [0, {self.n_features}), got [{fi.min()}, {fi.max()}]"
            )
        if not np.all(np.isfinite(th)):
            raise SearchError("thresholds must be finite")
        self.feature_index_ = fi.astype(np.int64)
        self.thresholds_ = th.astype(np.float32)
        return self

    @property
    def n_bits(self) -> int:
        self._check_fitted()
        return int(self.feature_index_.size)

    @property
    def n_bytes(self) -> int:
        """Bytes per packed code, B // 8."""
        return self.n_bits // 8

    def _check_fitted(self) -> None:
        if not hasattr(self, "feature_index_"):
            raise NotFittedError("this BitEncoder has no bits yet: call set_bits(...) or BoostSSC.fit(...)")

    def bits(self, features: np.ndarray) -> np.ndarray:
        """Unpacked bits: features ``(N, 16000)`` (or ``(N, 10, 40, 40)``) -> ``(N, B)`` bool."""
        self._check_fitted()
        f = np.asarray(features)
        if f.ndim >= 2 and f.shape[1:] != (self.n_features,):
            f = f.reshape(f.shape[0], -1)
        if f.ndim != 2 or f.shape[1] != self.n_features:
            raise SearchError(f"expected features of shape (N, {self.n_features}), got {np.shape(features)}")
        return f[:, self.feature_index_] > self.thresholds_

    def encode(self, features: np.ndarray) -> np.ndarray:
        """Packed codes: features ``(N, 16000)`` squared DTs (pixels^2; or ``(N, 10, 40, 40)``)
        -> ``(N, B // 8)`` uint8, faiss bit order (bit n = bit n % 8 of byte n // 8)."""
        return np.packbits(self.bits(features), axis=1, bitorder="little")


def unpack_codes(codes: np.ndarray, n_bits: int) -> np.ndarray:
    """Inverse of the packing: ``(N, B // 8)`` uint8 -> ``(N, B)`` bool."""
    return np.unpackbits(np.asarray(codes, np.uint8), axis=1, count=n_bits, bitorder="little").astype(bool)


def hamming_distances(code: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """Hamming distance of one packed code ``(B // 8,)`` to each of ``codes (N, B // 8)``: ``(N,)`` int64."""
    x = np.bitwise_xor(np.asarray(codes, np.uint8), np.asarray(code, np.uint8)[None, :])
    return np.bitwise_count(x).sum(axis=1, dtype=np.int64)


class Searcher:
    """k nearest tiny images: Hamming shortlist (faiss) + exact re-rank (the reference path).

    Needs faiss (the ``build`` extra): the tracker uses ``FastSearcher``, which does not.

    codes: ``(N, B // 8)`` uint8 packed codes of the database (``encoder.encode``).
    tiny: ``(N, 40, 40)`` uint8 tiny images of the database.
    dts: ``(N, 10, 40, 40)`` stored distance transforms: uint8 ``quantize_dt``
        codes (16 KB per entry) or uint16 squared pixels^2 (32 KB per entry).
        A ``np.memmap`` works and keeps them out of RAM until touched.
    encoder: the ``BitEncoder`` that made ``codes``.

    The faiss ``IndexBinaryFlat`` is built here (well under a second at
    100,000 entries) and searched with one thread.  The arrays are kept by
    reference, not copied.
    """

    def __init__(self, codes: np.ndarray, tiny: np.ndarray, dts: np.ndarray, encoder: BitEncoder):
        encoder._check_fitted()
        codes = np.ascontiguousarray(codes)
        tiny = check_tiny(tiny, name="tiny", batched=True)
        n = tiny.shape[0]
        if n == 0:
            raise SearchError("the database is empty")
        if codes.dtype != np.uint8 or codes.shape != (n, encoder.n_bytes):
            raise SearchError(
                f"codes: expected ({n}, {encoder.n_bytes}) uint8 for {n} images and a {encoder.n_bits}-bit "
                f"encoder, got {codes.shape} {codes.dtype}"
            )
        if dts.shape != (n, N_COLORS, TINY_SIZE, TINY_SIZE) or dts.dtype not in (np.uint8, np.uint16):
            raise SearchError(f"dts: expected ({n}, 10, 40, 40) uint8 or uint16, got {dts.shape} {dts.dtype}")
        self.codes = codes
        self.tiny = tiny
        self.dts = dts
        self.encoder = encoder
        import faiss  # here, not at the top: the tracker's FastSearcher needs none of its memory

        # faiss brings its own OpenMP pool; one thread so it does not fight the other stages
        faiss.omp_set_num_threads(1)
        self.index = faiss.IndexBinaryFlat(encoder.n_bits)
        self.index.add(codes)

    def __len__(self) -> int:
        return self.tiny.shape[0]

    def encode_query(self, query_tiny: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """query_tiny ``(40, 40)`` uint8 -> (exact squared DT ``(10, 40, 40)`` uint16, code ``(B // 8,)`` uint8)."""
        query_tiny = check_tiny(query_tiny, name="query_tiny", batched=False)
        dt = squared_distance_transforms(query_tiny)
        return dt, self.encoder.encode(dt.reshape(1, N_FEATURES))[0]

    def hamming_shortlist(self, code: np.ndarray, shortlist: int) -> tuple[np.ndarray, np.ndarray]:
        """Top-``shortlist`` database indices by Hamming distance to ``code``: (idx int64, hamming int32)."""
        m = min(int(shortlist), len(self))
        dist, idx = self.index.search(np.asarray(code, np.uint8).reshape(1, -1), m)
        return idx[0].astype(np.int64), dist[0]

    def search(
        self, query_tiny: np.ndarray, k: int = DEFAULT_K, shortlist: int = DEFAULT_SHORTLIST
    ) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest database entries to ``query_tiny`` ``(40, 40)`` uint8.

        Re-ranks the ``shortlist`` nearest codes by the exact image distance
        against the stored DTs (the query's own DT is exact).  Returns
        ``(indices (k,) int64, distances (k,) float64 pixels)`` sorted by
        distance, ties by index; fewer than k only if the database is smaller.
        """
        k, shortlist = self._check_k(k, shortlist)
        dt, code = self.encode_query(query_tiny)
        cand, _ = self.hamming_shortlist(code, shortlist)
        d = self._rerank(query_tiny, dt, cand)
        best = np.lexsort((cand, d))[:k]
        return cand[best], d[best]

    def _rerank(self, query_tiny: np.ndarray, query_dt: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """Exact image distances ``(M,)`` float64 from the query to the candidates ``(M,)``."""
        return distances_to(query_tiny, query_dt, self.tiny, self.dts, cand)

    def search_bruteforce(self, query_tiny: np.ndarray, k: int = DEFAULT_K) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest by exact image distance over the whole database (reference; ~0.3 s at 100,000)."""
        k, _ = self._check_k(k, k)
        query_tiny = check_tiny(query_tiny, name="query_tiny", batched=False)
        return bruteforce_knn(
            query_tiny, self.tiny, self.dts, k, query_dt=squared_distance_transforms(query_tiny)
        )

    def _check_k(self, k, shortlist) -> tuple[int, int]:
        if int(k) < 1:
            raise SearchError(f"k must be >= 1, got {k}")
        if int(shortlist) < int(k):
            raise SearchError(f"shortlist ({shortlist}) must be >= k ({k})")
        return min(int(k), len(self)), int(shortlist)


class FastSearcher(Searcher):
    """k nearest tiny images, the tracker's way: compiled Hamming scan + re-rank from pixel runs.

    codes: ``(N, B // 8)`` uint8 packed codes of the database (``encoder.encode``).
    store: the ``RerankStore`` of the same N entries (``rerank.h5``).  encoder: the
    ``BitEncoder`` that made ``codes``.

    Same methods and results as ``Searcher`` (shortlists, distances and neighbours identical:
    tests/runtime/test_fast_search.py), without faiss and without the distance-transform
    store.  ``tiny`` paints the database's tiny images from the store on demand; there is no
    ``dts``.  The codes are copied into 64-bit words twice, row-major for the index and word-major for
    the flat scan (2.4 MB each at 100,000 entries).
    index: None (the exact flat scan) or a callable that makes the ``CodeIndex`` over those
    words (``functools.partial(code_index.load_index, path)``): an inverted file for the
    databases that ``colorglove index-codes`` gave one (docs/scale.md).
    """

    def __init__(self, codes: np.ndarray, store: RerankStore, encoder: BitEncoder, *, index=None):
        encoder._check_fitted()
        if not isinstance(store, RerankStore):
            raise SearchError(f"store: expected a RerankStore, got {type(store).__name__}")
        n = len(store)
        if n == 0:
            raise SearchError("the database is empty")
        codes = np.asarray(codes)
        if codes.dtype != np.uint8 or codes.shape != (n, encoder.n_bytes):
            raise SearchError(
                f"codes: expected ({n}, {encoder.n_bytes}) uint8 for {n} entries and a {encoder.n_bits}-bit "
                f"encoder, got {codes.shape} {codes.dtype}"
            )
        # word-major for the vectorized scan (``colorglove.runtime.hamming``; 2.4 MB at 100,000)
        self.columns = ColumnCodes(codes)
        self.store = store
        self.tiny = store.tiny_images()
        self.encoder = encoder
        # how the shortlist is found: the exact flat scan unless the build stored another choice
        # (search_index.h5, ``colorglove.runtime.code_index.load_index``; a callable words -> CodeIndex)
        self.words = pack_words(codes)  # row-major (N, W) uint64: the index's and the references' layout
        self.index = CodeIndex(self.words, "flat") if index is None else index(self.words)
        if len(self.index.words) != n:
            raise SearchError(f"the index covers {len(self.index.words)} codes, not the {n} entries")

    def __len__(self) -> int:
        return len(self.store)

    @property
    def codes(self) -> np.ndarray:
        """The packed codes ``(N, B // 8)`` uint8, a view of ``words`` (``rank_of_true_neighbour``
        and the bench read them, the search does not)."""
        return self.words.view(np.uint8)[:, : self.encoder.n_bytes]

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel of a search now, not in the first frame."""
        self.search(self.tiny[0], k=1, shortlist=1)

    def hamming_shortlist(self, code: np.ndarray, shortlist: int) -> tuple[np.ndarray, np.ndarray]:
        """Top-``shortlist`` database indices by Hamming distance to ``code``: (idx int64, hamming int32),
        sorted by (distance, index) (the same set as faiss's)."""
        code = np.asarray(code, np.uint8).reshape(1, -1)
        if code.shape[1] != self.encoder.n_bytes:
            raise SearchError(f"code: expected {self.encoder.n_bytes} bytes, got {code.shape[1]}")
        return self._top(pack_words(code)[0], shortlist)

    def _top(self, query_words: np.ndarray, shortlist: int) -> tuple[np.ndarray, np.ndarray]:
        # the flat choice scans the word-major copy (the faster kernel, the same result); an
        # inverted file searches its own cells
        if self.index.kind == "flat":
            return self.columns.top(query_words, shortlist)
        return self.index.search(query_words, shortlist)

    def _rerank(self, query_tiny: np.ndarray, query_dt: np.ndarray, cand: np.ndarray) -> np.ndarray:
        return self.store.distances(query_tiny, query_dt, cand)

    def search(
        self, query_tiny: np.ndarray, k: int = DEFAULT_K, shortlist: int = DEFAULT_SHORTLIST
    ) -> tuple[np.ndarray, np.ndarray]:
        """``Searcher.search``'s result (the same indices and bit-identical distances), with the
        re-rank skipping the shortlisted entries that cannot be among the k nearest
        (``RerankStore.nearest``)."""
        k, shortlist = self._check_k(k, shortlist)
        query_tiny = check_tiny(query_tiny, name="query_tiny", batched=False)
        dt = squared_distance_transforms(query_tiny)
        # set_bits keeps the encoder's arrays int64 / float32, and the DT is uint16: one compiled signature
        words = self.columns.encode(dt.reshape(-1), self.encoder.feature_index_, self.encoder.thresholds_)
        cand, _ = self._top(words, shortlist)
        return self.store._nearest(query_tiny, dt, cand, k)

    def search_bruteforce(self, query_tiny: np.ndarray, k: int = DEFAULT_K) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest by exact image distance over the whole database (reference; 0.16 s CPU at 100,000)."""
        k, _ = self._check_k(k, k)
        query_tiny = check_tiny(query_tiny, name="query_tiny", batched=False)
        d = self.store.distances(query_tiny, squared_distance_transforms(query_tiny))
        best = np.lexsort((np.arange(d.size), d))[:k]  # ties go to the lower index, as bruteforce_knn
        return best.astype(np.int64), d[best]


__all__ = [
    "DEFAULT_K",
    "DEFAULT_SHORTLIST",
    "BitEncoder",
    "FastSearcher",
    "NotFittedError",
    "SearchError",
    "Searcher",
    "TinyImageError",
    "hamming_distances",
    "unpack_codes",
]
