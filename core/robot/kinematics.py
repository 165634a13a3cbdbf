"""Fast kinematics of one robot configuration for the retargeting solver.

:class:`RobotKinematics` runs one forward-kinematics pass per solver step and then gives the
Jacobians of many points fixed on links from it (key-points, sole points, collision points);
:func:`base_matrices` makes the floating base's (N, 4, 4) poses from positions and quaternions.
The general model API (any configuration, named joints) is :class:`~.model.RobotModel`.
"""
from __future__ import annotations

import numpy as np

from ..kin.so3 import quat_wxyz_to_matrix
from .model import RobotModel

__all__ = ["RobotKinematics", "base_matrices"]


class RobotKinematics:
    """FK and point Jacobians of one configuration of a :class:`RobotModel`, built for speed.

    ``fk(base_T, q)`` -> (L, 4, 4) world link poses (RobotModel.links order), remembering the
    world joint axes and origins; ``jacobian(links, points)`` -> (P, 3, 6 + J) for world points
    fixed on links: columns [root linear velocity (3), root angular velocity (3, world), q_dot]
    (the convention of ``RobotModel.point_jacobian(with_base=True)``).
    """

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        children: dict[str, list] = {}
        for j in model.joints:
            children.setdefault(j.parent, []).append(j)
        depth = {model.root_link: 0}
        order, stack = [], [model.root_link]
        while stack:
            ln = stack.pop()
            for j in reversed(children.get(ln, [])):
                depth[j.child] = depth[ln] + 1
                order.append(j)
                stack.append(j.child)
        li, ji = model.link_index, model.joint_index
        self.root = li[model.root_link]
        self.n_links, self.n_q = model.n_links, model.n_joints
        nj = len(order)
        self._ip = np.array([li[j.parent] for j in order], dtype=np.int64)
        self._ic = np.array([li[j.child] for j in order], dtype=np.int64)
        self._Tpj = np.array([j.T_parent_joint for j in order]).reshape(nj, 4, 4)
        self._Tjc = np.array([j.T_joint_child for j in order]).reshape(nj, 4, 4)
        self._has_jc = not np.allclose(self._Tjc, np.eye(4))
        mov = np.array([j.movable for j in order], dtype=bool)
        ax = np.array([j.axis for j in order]).reshape(nj, 3)
        self._ax = ax
        Kx = np.zeros((nj, 3, 3))
        Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -ax[:, 2], ax[:, 1], -ax[:, 0]
        Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = ax[:, 2], -ax[:, 1], ax[:, 0]
        rev = mov & np.array([j.type != "prismatic" for j in order])
        Kx[~rev] = 0.0
        self._Kx, self._KK = Kx, Kx @ Kx
        self._prism_j = mov & ~rev
        col = np.zeros(nj, dtype=np.int64)
        mul = np.zeros(nj)
        off = np.zeros(nj)
        for i, j in enumerate(order):
            if not j.movable:
                continue
            if j.mimic is not None:
                col[i], mul[i], off[i] = ji[j.mimic.joint], j.mimic.multiplier, j.mimic.offset
            else:
                col[i], mul[i] = ji[j.name], 1.0
        self._col, self._mul, self._off = col, mul, off
        # levels: joints whose child is at the same tree depth (parents are all done before)
        dj = np.array([depth[j.child] for j in order])
        self._levels = [np.flatnonzero(dj == d) for d in range(1, int(dj.max()) + 1)] if nj else []
        self._mov = np.flatnonzero(mov)
        k = len(self._mov)
        self.n_movable = k
        M = np.zeros((k, self.n_q))
        M[np.arange(k), col[self._mov]] = mul[self._mov]
        self._map = M
        self._prismatic = self._prism_j[self._mov]
        step_of_child = {int(self._ic[i]): i for i in range(nj)}
        kk_of_step = {int(s): kk for kk, s in enumerate(self._mov)}
        anc = np.zeros((self.n_links, k))
        for l in range(self.n_links):
            cur = l
            while cur in step_of_child:
                s = step_of_child[cur]
                if s in kk_of_step:
                    anc[l, kk_of_step[s]] = 1.0
                cur = int(self._ip[s])
        self._anc = anc
        self._TJ = np.zeros((nj, 4, 4))
        self.axes = np.zeros((k, 3))
        self.origins = np.zeros((k, 3))
        self.T = None

    def fk(self, base_T: np.ndarray, q: np.ndarray) -> np.ndarray:
        qv = self._mul * np.asarray(q, dtype=np.float64)[self._col] + self._off
        s, c = np.sin(qv), np.cos(qv)
        M = np.zeros((len(qv), 4, 4))
        M[:, :3, :3] = np.eye(3) + s[:, None, None] * self._Kx + (1.0 - c)[:, None, None] * self._KK
        M[:, 3, 3] = 1.0
        if self._prism_j.any():
            M[self._prism_j, :3, 3] = qv[self._prism_j, None] * self._ax[self._prism_j]
        if self._has_jc:
            M = M @ self._Tjc
        T = np.empty((self.n_links, 4, 4))
        T[self.root] = base_T
        TJ = self._TJ
        for lv in self._levels:
            tj = T[self._ip[lv]] @ self._Tpj[lv]
            TJ[lv] = tj
            T[self._ic[lv]] = tj @ M[lv]
        mv = self._mov
        self.axes = np.einsum("kij,kj->ki", TJ[mv, :3, :3], self._ax[mv])
        self.origins = TJ[mv, :3, 3].copy()
        self.T = T
        return T

    def jacobian(self, links: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(P, 3, 6 + J) Jacobians of world ``points`` (P, 3) fixed on ``links`` (P,) (after :meth:`fk`)."""
        P = len(links)
        d = points[:, None, :] - self.origins[None]                    # (P, K, 3)
        cr = np.cross(self.axes[None], d)
        if self._prismatic.any():
            cr[:, self._prismatic] = self.axes[self._prismatic]
        cr *= self._anc[links][:, :, None]
        J = np.empty((P, 3, 6 + self.n_q))
        J[:, :, 6:] = np.einsum("pkc,kj->pcj", cr, self._map)
        J[:, :, :3] = np.eye(3)
        r = points - self.T[self.root, :3, 3]                          # v = v_root + w x r
        J[:, 0, 3], J[:, 0, 4], J[:, 0, 5] = 0.0, r[:, 2], -r[:, 1]
        J[:, 1, 3], J[:, 1, 4], J[:, 1, 5] = -r[:, 2], 0.0, r[:, 0]
        J[:, 2, 3], J[:, 2, 4], J[:, 2, 5] = r[:, 1], -r[:, 0], 0.0
        return J


def base_matrices(p: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4, 4) base poses from positions (N, 3) m and quaternions (N, 4) (w, x, y, z)."""
    B = np.tile(np.eye(4), (len(p), 1, 1))
    B[:, :3, :3] = quat_wxyz_to_matrix(quat_wxyz)
    B[:, :3, 3] = p
    return B
