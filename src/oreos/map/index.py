"""k-nearest-neighbour search over place descriptors, and the search index a map keeps on disk.

:class:`DescriptorIndex`: exact brute force in numpy, chosen by measurement
over a faiss flat index (batch 1, 2 cores, median: 5,000 x 64: 0.044 vs
0.036 ms; 5,000 x 256: 0.12 vs 0.22 ms; 20,000 x 64: 0.16 vs 0.36 ms;
100,000 x 64: 0.77 vs 2.6 ms; 100,000 x 256: 8.2 vs 12.9 ms), or an
approximate faiss IVF (trained on the map's own descriptors) or HNSW index
for large maps.

A map is written with its index (:meth:`DescriptorIndex.save`, the file
``index.faiss`` beside the arrays; exact search needs no file) and loads it
instead of rebuilding it (:meth:`DescriptorIndex.open`): the IVF lists are
memory-mapped (``faiss.IO_FLAG_MMAP``), so start-up reads only the coarse
quantizer. IVF stores 8-bit scalar-quantized vectors by default
(``codec="sq8"``: a quarter of the float32 vectors' bytes, which is what a
1,000,000-place map's index costs in memory once its lists are touched);
``codec="flat"`` keeps float32. Adding places to a trained index
(:meth:`DescriptorIndex.extended`) needs no retraining. Speed and recall@1
against exact search: ``benchmarks/bench_scale.py``, ``docs/scale.md``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from oreos.errors import ConfigError, MapError

log = logging.getLogger(__name__)

AUTO_APPROX_MIN_PLACES = 50_000
"""From this many places ``index="auto"`` uses the approximate IVF index (exact search of 100,000 places took
8 ms a query on the loaded 2-core machine, docs/scale.md; 10,000: 0.3 ms)."""
SEARCH_THREADS = 1
"""faiss threads of one query's search: with 2, OpenMP's hand-offs on the shared machine cost more than the
search (IVF at 1,000,000 places: 3.9 ms with 2 threads at 32-128 lists probed)."""
INDEX_FILE = "index.faiss"
IVF_CODECS = ("sq8", "flat")


def default_nlist(n: int) -> int:
    """IVF lists for ``n`` places: 4 sqrt(n), at most 4,096 (about 250 places a list at 1,000,000)."""
    return max(1, min(4096, int(4 * np.sqrt(max(n, 1)))))


def default_nprobe(nlist: int) -> int:
    """Lists searched per query: 1/64 of them, at least 16 (measured in ``docs/scale.md``)."""
    return max(16, nlist // 64)


class DescriptorIndex:
    """k-nearest-neighbour search over place descriptors (L2 distance).

    ``kind``: ``"exact"`` (numpy brute force: ``|v|^2 - 2 v.q``, argpartition),
    ``"hnsw"`` (faiss ``IndexHNSWFlat``, approximate), ``"ivf"`` (faiss IVF,
    approximate, ``codec`` ``sq8`` or ``flat``), or ``"auto"`` (exact below
    :data:`AUTO_APPROX_MIN_PLACES` places, else IVF). ``v`` may be
    memory-mapped; exact search reads it on the first search, not before.
    """

    def __init__(self, v: np.ndarray, kind: str = "auto", *, hnsw_m: int = 32, ef_search: int = 64,
                 ef_construction: int = 80, nlist: int | None = None, nprobe: int | None = None,
                 num_threads: int = 2, codec: str = "sq8", _faiss: Any = None) -> None:
        if v.ndim != 2:
            raise ConfigError(f"descriptors must be (N, D), got shape {v.shape}")
        if v.dtype != np.float32:
            v = np.ascontiguousarray(v, dtype=np.float32)
        if kind == "auto":
            kind = "ivf" if len(v) >= AUTO_APPROX_MIN_PLACES else "exact"
        if kind not in ("exact", "hnsw", "ivf"):
            raise ConfigError(f"index kind {kind!r} unknown; choose exact, hnsw, ivf or auto")
        if codec not in IVF_CODECS:
            raise ConfigError(f"IVF codec {codec!r} unknown; choose {' or '.join(IVF_CODECS)}")
        nlist = nlist or default_nlist(len(v))
        if kind == "ivf" and _faiss is None and 0 < len(v) < nlist:
            log.info("%d places are too few for an IVF index of %d lists (faiss needs one place a list); "
                     "using exact search, which is as fast at this size", len(v), nlist)
            kind = "exact"
        self.kind = kind
        self.v = v
        self.dim = int(v.shape[1])
        self.params: dict[str, Any] = {}
        self._sq: np.ndarray | None = None
        self._faiss = _faiss
        self._path: Path | None = None
        """The file a memory-mapped index was opened from (read whole again to be modified)."""
        self._num_threads = num_threads
        if _faiss is not None or kind == "exact" or not len(v):
            if _faiss is not None:
                self.params = _params_of(_faiss)
            return
        import faiss

        faiss.omp_set_num_threads(num_threads)
        vv = np.ascontiguousarray(v)
        if kind == "hnsw":
            index = faiss.IndexHNSWFlat(self.dim, hnsw_m)
            index.hnsw.efConstruction = ef_construction
            index.add(vv)
            index.hnsw.efSearch = ef_search
        else:
            quantizer = faiss.IndexFlatL2(self.dim)
            if codec == "sq8":
                index = faiss.IndexIVFScalarQuantizer(quantizer, self.dim, nlist, faiss.ScalarQuantizer.QT_8bit)
            else:
                index = faiss.IndexIVFFlat(quantizer, self.dim, nlist)
            cap = 64 * nlist
            train = vv if len(vv) <= cap else vv[np.sort(np.random.default_rng(0).choice(len(vv), cap, replace=False))]
            index.train(train)
            for a in range(0, len(vv), 100_000):
                index.add(vv[a:a + 100_000])
            index.nprobe = nprobe or default_nprobe(nlist)
        self._faiss = index
        self.params = _params_of(index)

    def __len__(self) -> int:
        return len(self.v)

    # ---------------------------------------------------------------- persistence
    def save(self, path: Path) -> dict[str, Any]:
        """Write the faiss index to ``path`` (nothing for exact search); returns the manifest's ``index`` entry."""
        entry: dict[str, Any] = {"kind": self.kind, **self.params}
        if self._faiss is not None:
            import faiss

            faiss.write_index(self._faiss, str(path))
            entry.update(file=Path(path).name, size=int(self._faiss.ntotal))
        return entry

    @classmethod
    def open(cls, path: Path, v: np.ndarray, entry: dict[str, Any], *, num_threads: int = 2,
             source: str | None = None) -> DescriptorIndex:
        """The index a map was saved with: IVF lists memory-mapped, HNSW read whole. ``source``: where faiss
        reads it (the file the map opened at load, ``/proc/self/fd/N``), if not ``path``."""
        kind = entry["kind"]
        if kind == "exact":
            return cls(v, "exact")
        import faiss

        faiss.omp_set_num_threads(num_threads)
        try:
            index = faiss.read_index(source or str(path), faiss.IO_FLAG_MMAP if kind == "ivf" else 0)
        except RuntimeError as exc:
            raise MapError(f"{path}: not a readable faiss index ({str(exc).splitlines()[0][:160]}); "
                           "rebuild it with `oreos map index`") from None
        if index.ntotal != len(v) or index.d != v.shape[1]:
            raise MapError(f"{path}: indexes {index.ntotal} places of {index.d} dims, the map has {len(v)} of "
                           f"{v.shape[1]}; rebuild it with `oreos map index`")
        if kind == "ivf" and entry.get("nprobe"):
            faiss.extract_index_ivf(index).nprobe = int(entry["nprobe"])
        out = cls(v, kind, num_threads=num_threads, _faiss=index)
        out._path = Path(source or path) if kind == "ivf" else None
        return out

    def _modifiable(self) -> Any:
        """A copy of the faiss index in memory (an IVF index opened memory-mapped is read whole again)."""
        import faiss

        if self._path is not None:
            return faiss.read_index(str(self._path))
        return faiss.clone_index(self._faiss)

    def extended(self, v_all: np.ndarray, start: int) -> DescriptorIndex:
        """This index with the places ``v_all[start:]`` added (``v_all[:start]`` must be the indexed ones);
        an IVF index keeps its training, an HNSW graph grows, exact search just sees the new ``v``."""
        if self._faiss is None:
            return DescriptorIndex(v_all, "exact")
        index = self._modifiable()
        if index.ntotal != start:
            raise MapError(f"the index holds {index.ntotal} places, expected {start}")
        for a in range(start, len(v_all), 100_000):
            index.add(np.ascontiguousarray(v_all[a:min(len(v_all), a + 100_000)], dtype=np.float32))
        return DescriptorIndex(v_all, self.kind, _faiss=index, num_threads=self._num_threads)

    def rebuilt(self, v_all: np.ndarray) -> DescriptorIndex:
        """The same trained index over other places (a session removed, maps merged): no retraining for IVF."""
        if self.kind != "ivf":
            return DescriptorIndex(v_all, self.kind)
        index = self._modifiable()
        index.reset()
        return DescriptorIndex(np.zeros((0, self.dim), np.float32), "ivf", _faiss=index).extended(v_all, 0)

    # ---------------------------------------------------------------- search
    def search(self, query: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(indices, distances)`` of the ``k`` nearest places, nearest first; (B, k) for (B, D) queries."""
        q = np.asarray(query, dtype=np.float32)
        single = q.ndim == 1
        q = np.atleast_2d(q)
        if q.shape[1] != self.dim:
            raise ConfigError(f"query descriptor has {q.shape[1]} dims, the map's have {self.dim}")
        k = max(1, min(int(k), len(self.v)))
        if len(self.v) == 0:
            idx, dist = np.zeros((len(q), 0), np.int64), np.zeros((len(q), 0), np.float32)
        elif self._faiss is None:
            if self._sq is None:
                self._sq = np.einsum("ij,ij->i", self.v, self.v)
            # einsum, not BLAS, for maps up to 50,000 places: OpenBLAS's thread pool fights torch's
            # OpenMP threads (measured in the localizer: q @ v.T median 20 ms, min 0.1 ms at
            # 5,000 x 128; einsum 0.35 ms, steady); BLAS above, where its threads pay off
            dots = np.einsum("bd,nd->bn", q, self.v) if len(self.v) <= 50_000 else q @ self.v.T
            d2 = self._sq[None, :] - 2.0 * dots + np.einsum("ij,ij->i", q, q)[:, None]
            if k < d2.shape[1]:
                part = np.argpartition(d2, k - 1, axis=1)[:, :k]
            else:
                part = np.broadcast_to(np.arange(d2.shape[1]), d2.shape).copy()
            sub = np.take_along_axis(d2, part, axis=1)
            order = np.argsort(sub, axis=1, kind="stable")
            idx = np.take_along_axis(part, order, axis=1).astype(np.int64)
            dist = np.sqrt(np.maximum(np.take_along_axis(sub, order, axis=1), 0.0)).astype(np.float32)
        else:
            import faiss

            faiss.omp_set_num_threads(SEARCH_THREADS if len(q) == 1 else self._num_threads)
            d2, idx = self._faiss.search(np.ascontiguousarray(q), k)
            idx = idx.astype(np.int64)
            dist = np.sqrt(np.maximum(d2, 0.0)).astype(np.float32)
            if (idx < 0).any():  # fewer than k found in the probed lists: pad with the nearest found
                idx = np.where(idx < 0, idx[:, :1], idx)
        return (idx[0], dist[0]) if single else (idx, dist)

    def describe(self) -> str:
        """One line for people: kind and parameters."""
        extra = ", ".join(f"{k} {v}" for k, v in self.params.items())
        return f"{self.kind} over {len(self):,} places" + (f" ({extra})" if extra else "")


def _params_of(index: Any) -> dict[str, Any]:
    import faiss

    try:
        ivf = faiss.downcast_index(faiss.extract_index_ivf(index))
    except RuntimeError:
        ivf = None
    if ivf is not None:
        codec = "sq8" if isinstance(ivf, faiss.IndexIVFScalarQuantizer) else "flat"
        return {"nlist": int(ivf.nlist), "nprobe": int(ivf.nprobe), "codec": codec}
    hnsw = getattr(index, "hnsw", None)
    return {"ef_search": int(hnsw.efSearch)} if hnsw is not None else {}


def recall_at_1(approx: DescriptorIndex, exact: DescriptorIndex, queries: np.ndarray) -> float:
    """Share of ``queries`` whose nearest place by ``approx`` is the nearest by exact search."""
    a, _ = approx.search(queries, 1)
    e, _ = exact.search(queries, 1)
    return float((a[:, 0] == e[:, 0]).mean())
