"""The localizer's knobs (:class:`LocalizerConfig`), each with what it was measured on."""

from __future__ import annotations

from dataclasses import dataclass, field

from oreos.registration import RegistrationConfig


@dataclass(frozen=True)
class LocalizerConfig:
    """Knobs of the localizer (defaults tuned on simulated and KITTI HDL-64E scans)."""

    k: int = 5
    """Candidates retrieved and verified by registration (demo, shipped oreos-eq: k=3 localized 82.5%,
    k=5 91.2% of the queries, no wrong pose either way; the first verified candidate ends the search)."""
    yaw_offsets_deg: tuple[float, ...] = (180.0, -10.0, 10.0)
    """Extra yaw hypotheses (added to the estimate), tried in this order when no candidate reaches
    ``accept_fitness``: the reverse direction (the typical failure of a yaw head), then +-10 deg
    (VGICP converges from about +-8 deg on simulated scans, +-15 deg on the KITTI 08 pair)."""
    min_fitness: float = 0.55
    """Best fitness below this: ``success=False``. Measured on simulated HDL-64E pairs: a wrong place
    reaches at most 0.27, a right one 0.57-0.91 (median 0.72); KITTI 08 720/1500: 0.81 right, <= 0.20 wrong.
    Damaged queries of the benchmark's change world (60 each, clean / crop30 / sector90 / rings_half):
    right 0.68-0.97, wrong up to 0.50 (a scan cropped at 30 m: 0.43-0.48), which 0.4 let through as
    successes (5 wrong poses in 100 cropped queries, ``docs/results.md`` before this change)."""
    accept_fitness: float = 0.55
    """A try reaching this fitness ends the search after its round (every candidate's try of the same hypothesis;
    the best fitness wins); one reaching ``sure_fitness`` ends it at once."""
    sure_fitness: float = 0.7
    """A try reaching this fitness ends the search at once. Below it a first fit is not trusted alone: on a
    simulated street of repeated houses (c1f9049) a query turned by 77 deg fitted a place 6 m away at 0.66, 0.53 m
    off, and was reported a success; the next candidate fitted 0.88, 0 m off. Right alignments of real scans here
    fit 0.75-0.89 (KITTI 08, MulRan, the HDL-32E pair: docs/cross_sensor.md), simulated ones 0.57-0.91. On the
    quick benchmark's change and dense worlds (150 queries x clean / sector90 / rings_half / crop30 each,
    ``benchmarks/sure_fitness.py``) 0.7 and 0.55 gave the same successes, no wrong one, and 1.00-1.45 ICP tries
    a query on average (0.01 more at most)."""
    max_correction_m: float = 20.0
    """ICP moving the query farther than this from the candidate place: ``success=False``. (In the
    demo, a correct alignment 10.3 m from its candidate, fitness 0.77, 4 mm error, was rejected at 10 m.)"""
    min_points: int = 1000
    """Fewer valid points than this: a tiny scan, ``success=False``."""
    max_outside_fov: float = 0.10
    """More than this share of points outside the sensor's vertical field of view (+-3 deg), beyond the share of
    the map's own scans (recorded at build; 0 for the sensor's own scans, a third for OS1-64 scans in the
    HDL-64E projection of the shipped models): another sensor."""
    min_row_share: float = 0.4
    """The scan must fill at least this share of the image rows (2% of a row's pixels) that the map's scans fill
    (recorded at build; all for the sensor's own scans, 22 of 64 for HDL-32E scans in an HDL-64E image):
    else another sensor. 40 %, not half: a real scan with every other ring removed fills 30 of the OS1-64's 64
    rows (its own scans fill 60), and is no other LiDAR's."""
    min_col_share: float = 0.5
    """The scan must fill at least this share of the image columns (2% of a column's pixels) of the map's sensor:
    else another sensor (a limited-field LiDAR's scan, the Livox Avia's 70 deg, in a map of a spinning one)."""
    min_fill_ratio: float = 0.5
    """The scan must fill at least this share of the image pixels that the map's scans fill (median,
    recorded at build time): else another sensor. Real and simulated HDL-64E scans fill about 0.75-0.8
    of a 64x900 image; a real NCLT HDL-32E scan fills 0.12 of it."""
    preload: int = 0
    """Map places prepared for registration at load (within ``cache_mb``); the others on first use (5-10 ms
    each). 0: start-up reads no cloud (measured: 1,000 places took 9 s and 1.5 GB at start-up)."""
    cache_mb: float = 128.0
    """Prepared places kept in memory, in megabytes (estimated, :attr:`PreparedTarget.nbytes`, about 1.8 MB a
    place of a simulated HDL-64E map: about 70 places); the least recently used are dropped. With 200 a
    localizer of a 10^6-place map reached 659 MB RSS after 1,000 queries (torch about 240 MB, the index's
    touched lists about 150 MB); 128 is for the 600 MB target (docs/scale.md)."""
    cache_size: int = 1_000_000
    """At most this many prepared places as well (the bound that counts is ``cache_mb``)."""
    max_icp_tries: int = 12
    """ICP alignments per query at most (was 4 hypotheses x k = 20 for a query that fails), tried candidates
    first, then hypotheses: then the query fails, never a success by a lowered bar. On the 1,000-place
    simulated map (500 revisit queries) every success came from the first try; the 15 failures used all 20
    (up to 322 ms), docs/scale.md."""
    max_icp_tries_without_yaw: int = 36
    """The same for a model without a yaw estimate (12 guesses a candidate: 3 candidates' worth)."""
    confident_yaw: float = 0.95
    """A candidate whose yaw confidence reaches this gets only its yaw estimate and the first offset (+180 deg,
    a yaw head's typical confident mistake) tried, not the +-10 deg ones: on that map the first candidates
    of successes had 0.98-1.0 (5th percentile 0.98), those of
    failures 0.32-0.78. > 1: every candidate gets every hypothesis."""
    prefetch: bool = True
    """Prepare the first candidate in a helper thread while the yaw and the query's cloud are computed
    (False: when it is first tried, in line)."""
    max_slide_ratio: float = 0.9
    """An alignment that fits this well or better slid ``slide_m`` in some horizontal direction is not unique:
    ``success=False`` (0: not checked). On the benchmark's change world (100 queries cropped at 30 m, 100
    clean) right alignments gave 0.35-0.83 and the one wrong success (4.6 m off along a street, fitness
    0.67) 1.02 (``registration.slide_ratio``)."""
    slide_m: float = 2.0
    min_distinctness: float = 0.5
    """The ambiguity check (0: off): the accepted alignment must explain at least this share of the query's points
    that its strongest rival (the best other try whose pose lies more than ``rival_m`` away) leaves unexplained,
    ``(f - f_rival) / (1 - f_rival)`` (:func:`oreos.localization.verification.distinctness`); else ``not_verified``, no pose,
    and a reason naming both places and fits. On the full benchmark's dense world (streets of repeated houses)
    4 of 100 queries cropped at 30 m were wrong successes without it: fits 0.58-0.62 on look-alike places 7-30 m
    from the truth (the true place not among the k candidates; from the truth it fits 0.94-0.96), rivals 0.40-0.52,
    distinctness 0.19-0.33. Right successes of the dense (6 conditions) and change worlds (clean, sector90,
    rings_half, crop30), 100 queries each: 0.59 or more. ``benchmarks/ambiguity.py`` (dense x 6, change x
    sector90 / crop30): the 4 wrong successes refused, no other query refused, the same right successes."""
    rival_m: float = 5.0
    """Alignments whose poses lie farther apart than this are rivals (``min_distinctness``): closer, ICP from
    neighbouring places converging onto (nearly) the same pose, which agrees with the accepted one."""
    rival_tries: int = 1
    """A sure fit ends the search before the other candidates are tried; then up to this many of them whose place
    lies more than ``rival_m`` from its pose are tried (at their yaw estimate) as its rivals (0: the check sees only
    the search's tries; an unsure fit's round has tried every candidate already), and only those close to it in
    descriptor distance (``rival_max_gap``). It is what catches a place mapped twice (the same scan at two poses).
    Cost before ``rival_max_gap`` (``benchmarks/ambiguity.py``, dense x 6 conditions, change
    x sector90 / crop30, 100 queries each): 0.42-0.61 more ICP tries a query on average (1.55-4.35 without the check,
    the most still 12), median CPU time 1.4-14 ms more on a loaded 2-core machine (32-56 ms without; that run's
    noise: 0, the same ICP work as no check, came out 1.8 ms faster to 5.2 ms slower); with 0 no extra try
    and still the same 4 refusals there."""
    rival_max_gap: float = 0.1
    """Of the candidates ``rival_tries`` may try, only those whose descriptor distance (``1 -`` aligned similarity
    after re-ranking, else the ``v`` distance) is at most this above the accepted candidate's: the places that
    look like it (a place mapped twice: the same distance, 0). The others are places the descriptors already tell
    apart, whose try, after a sure fit, found no rival: on the 80-place simulated KITTI 00 replay map (80 queries
    of its second drive, ``benchmarks/bench_query.py``) 71 queries made that try, at gaps 0.03-0.69 (median 0.63),
    and none of the 71 came out a rival (more than ``rival_m`` away with a distinctness below
    ``min_distinctness``); with 0.1 the ICP tries fell from 1.93 to 1.05 a query, every success the same. On the
    300-place one (150 queries): 130 such tries at gaps 0.14-0.70, the 99 more than ``rival_m`` away of
    distinctness 0.71 or more.
    A large value: every far candidate is tried, as before."""
    max_similarity_gap: float = 1.0
    """Candidates whose aligned similarity (re-ranking) is more than this below the best one's are not
    verified (1: all ``k`` are)."""
    rerank: int = 50
    """Places of the ``v`` search re-ranked by the aligned correlation of ``w`` (models with an equivariant ``w``;
    1: no re-ranking). ``oreos benchmark`` reports both: rows ``/ v`` and ``/ rerank`` of docs/results.md. On the
    validation world 210 (400 places, damaged queries) 50 gave 95.2 % mean recall@1 against 89.8 % with 25, for
    about 1.6 ms a query (``benchmarks/val_retrieval.py --rerank``)."""
    index: str = "auto"
    """kNN index over ``v``: ``exact`` (numpy), ``hnsw`` / ``ivf`` (faiss, approximate, for maps of
    hundreds of thousands of places), ``auto`` (exact below 50,000 places; a map saved with an index uses it)."""
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    sensor: str | None = None
    """The queries' LiDAR (a preset name or a sensor file) when it is not the map's (``oreos localize --sensor``,
    ``oreos serve --sensor``): queries are checked against it; None: the map's sensor."""

    def __post_init__(self) -> None:
        from oreos.errors import ConfigError

        if self.k < 1:
            raise ConfigError(f"k must be >= 1, got {self.k}")
        if self.rerank < 1:
            raise ConfigError(f"rerank must be >= 1 (1: no re-ranking), got {self.rerank}")
        if not 0.0 <= self.min_fitness <= 1.0 or not 0.0 <= self.accept_fitness <= self.sure_fitness <= 1.0:
            raise ConfigError("min_fitness, accept_fitness <= sure_fitness must lie in [0, 1]")
        if not self.max_slide_ratio >= 0 or not self.slide_m > 0:
            raise ConfigError("max_slide_ratio must be >= 0 (0: not checked) and slide_m > 0")
        if not 0 <= self.min_distinctness <= 1 or not self.rival_m > 0 or self.rival_tries < 0:
            raise ConfigError("min_distinctness must lie in [0, 1] (0: not checked), rival_m > 0, rival_tries >= 0")
        if not self.rival_max_gap >= 0:
            raise ConfigError(f"rival_max_gap must be >= 0, got {self.rival_max_gap}")
        if not self.cache_mb >= 0 or min(self.max_icp_tries, self.max_icp_tries_without_yaw) < 1 or self.preload < 0:
            raise ConfigError("cache_mb must be >= 0, max_icp_tries(_without_yaw) >= 1 and preload >= 0")
