"""A map place's covariances, estimated once and stored, handed back to small_gicp at query time.

small_gicp's covariance of a point (``estimate_covariances``, GICP/VGICP) is the covariance of its
``num_neighbors`` nearest points regularised to a plane: eigenvectors kept, eigenvalues replaced by
``(1e-3, 1, 1)``. So it is ``I - (1 - 1e-3) n n^T`` (``n`` the unit normal, the smallest eigenvector), 4x4 with a
zero last row and column, or the identity where too few neighbours were found: three numbers a point, whatever
its sign. :func:`stored_normals` computes them (``int16``, ``n * 32767``; ``(0, 0, 0)`` for an identity) and
:func:`covariances_from_normals` turns them back into covariances, within 1e-4 of the estimated ones
(``tests/test_map_normals.py``).

small_gicp 1.0.1 has no call that takes covariances: a ``PointCloud`` is built from points only and its
covariances are read-only copies. But the cloud a ``PointCloud(points)`` makes already holds a covariance a
point (zeros), in a ``std::vector<Eigen::Matrix4d>`` behind the pybind11 object, and
:func:`cloud_with_covariances` writes the stored ones there. That leans on two layouts, pybind11's instance
(the C++ object's address right after the Python object header) and small_gicp's ``PointCloud`` (three vectors:
points, normals, covariances), so it is used only with small_gicp 1.0.1 and after a check on a probe cloud
(the vectors' sizes and contents, a written covariance read back through small_gicp's own ``cov(i)``); each
cloud is checked again (sizes before the write, its first and last covariance after). Anything else gives
``None`` and the caller estimates the covariances as before.
"""

from __future__ import annotations

import ctypes
import logging

import numpy as np
import small_gicp

log = logging.getLogger(__name__)

PLANE_EIGENVALUE = 1e-3
"""The smallest eigenvalue small_gicp gives a point's covariance (the others are 1)."""
NORMAL_SCALE = 32767
"""Stored normals are ``round(n * NORMAL_SCALE)`` in int16: about 3e-5 a component."""
_SMALL_GICP_VERSION = "1.0.1"
_LAYOUT: list[bool] = []


def estimated_covariances(xyz: np.ndarray, num_neighbors: int) -> np.ndarray:
    """``(N, 4, 4)`` float64: small_gicp's own covariances of ``xyz`` (``(N, 3)`` float64), as
    :func:`~oreos.registration.icp.prepare_target` estimates them (its neighbours from a kd-tree of the points)."""
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    cloud = small_gicp.PointCloud(xyz)
    if len(xyz) < num_neighbors:
        return np.tile(np.eye(4), (len(xyz), 1, 1))
    small_gicp.estimate_covariances(cloud, small_gicp.KdTree(xyz, num_threads=1), num_neighbors=num_neighbors,
                                    num_threads=1)
    return np.asarray(cloud.covs(), dtype=np.float64).reshape(len(xyz), 4, 4)


def normals_of_covariances(covs: np.ndarray) -> np.ndarray:
    """``(N, 3)`` int16 normals (:data:`NORMAL_SCALE`) of plane-regularised covariances; identity: zeros."""
    m = np.eye(3)[None] - np.asarray(covs, dtype=np.float64)[:, :3, :3]  # (1 - eps) n n^T, or 0 for an identity
    j = np.argmax(np.einsum("nii->ni", m), axis=1)
    col = np.take_along_axis(m, j[:, None, None], axis=2)[:, :, 0]  # (1 - eps) n n_j: n up to a factor
    norm = np.linalg.norm(col, axis=1, keepdims=True)
    n = np.divide(col, norm, out=np.zeros_like(col), where=norm > 0.5 * (1.0 - PLANE_EIGENVALUE) / 3.0)
    return np.round(n * NORMAL_SCALE).astype(np.int16)


def stored_normals(xyz: np.ndarray, num_neighbors: int) -> np.ndarray:
    """``(N, 3)`` int16: what a map stores of ``xyz``'s covariances (see the module docstring)."""
    return normals_of_covariances(estimated_covariances(xyz, num_neighbors))


def covariances_from_normals(normals: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` float64 covariances ``I - (1 - 1e-3) n n^T`` (3x3 block) of stored normals; zeros: identity."""
    n = np.asarray(normals, dtype=np.float64)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    covs = np.zeros((len(n), 4, 4))
    covs[:, :3, :3] = np.eye(3)[None] - (1.0 - PLANE_EIGENVALUE) * n[:, :, None] * n[:, None, :]
    covs[norm[:, 0] == 0, 3, 3] = 1.0  # small_gicp's identity where it found too few neighbours
    return covs


def _vectors(cloud: small_gicp.PointCloud) -> tuple[int, ...]:
    """(begin, end) of the points, normals and covariances vectors of ``cloud``'s C++ object."""
    obj = ctypes.c_void_p.from_address(id(cloud) + 2 * ctypes.sizeof(ctypes.c_void_p)).value
    if not obj:
        return ()
    words = (ctypes.c_uint64 * 9).from_address(obj)
    return tuple(int(words[k]) for k in (0, 1, 3, 4, 6, 7))


def _writable(cloud: small_gicp.PointCloud, n: int) -> int | None:
    """Address of ``cloud``'s covariances if its vectors have the sizes of ``n`` points, else None."""
    v = _vectors(cloud)
    if len(v) != 6 or not all(v) or v[1] - v[0] != 32 * n or v[5] - v[4] != 128 * n:
        return None
    return v[4]


def _layout_ok() -> bool:
    """Whether :func:`cloud_with_covariances` may write into small_gicp's clouds here (checked once)."""
    if not _LAYOUT:
        ok = False
        try:
            from importlib.metadata import version

            if version("small_gicp") == _SMALL_GICP_VERSION:
                pts = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.5]])
                probe = small_gicp.PointCloud(pts)
                v = _vectors(probe)
                if len(v) == 6 and all(v) and v[1] - v[0] == 96 and v[3] - v[2] == 96 and v[5] - v[4] == 384:
                    seen = np.ctypeslib.as_array((ctypes.c_double * 12).from_address(v[0])).reshape(3, 4)
                    if np.array_equal(seen[:, :3], pts) and np.array_equal(seen[:, 3], np.ones(3)):
                        want = np.arange(48, dtype=np.float64).reshape(3, 4, 4)
                        ctypes.memmove(v[4], np.ascontiguousarray(want.transpose(0, 2, 1)).ctypes.data, want.nbytes)
                        ok = all(np.array_equal(probe.cov(i), want[i]) for i in range(3))
        except Exception:  # noqa: BLE001 - any surprise: estimate instead
            ok = False
        if not ok:
            log.info("small_gicp is not %s with the layout checked here: map places' covariances are estimated",
                     _SMALL_GICP_VERSION)
        _LAYOUT.append(ok)
    return _LAYOUT[0]


def cloud_with_covariances(xyz: np.ndarray, covs: np.ndarray) -> small_gicp.PointCloud | None:
    """A small_gicp cloud of ``xyz`` (``(N, 3)`` float64) holding the covariances ``covs`` (``(N, 4, 4)``),
    or None where small_gicp's layout is not the one checked (the caller estimates them then)."""
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    n = len(xyz)
    if n == 0 or covs.shape != (n, 4, 4) or not _layout_ok():
        return None
    cloud = small_gicp.PointCloud(xyz)
    address = _writable(cloud, n)
    if address is None:
        return None
    col_major = np.ascontiguousarray(np.asarray(covs, dtype=np.float64).transpose(0, 2, 1))  # Eigen's order
    ctypes.memmove(address, col_major.ctypes.data, col_major.nbytes)
    if not (np.array_equal(cloud.cov(0), covs[0]) and np.array_equal(cloud.cov(n - 1), covs[n - 1])):
        return None
    return cloud
