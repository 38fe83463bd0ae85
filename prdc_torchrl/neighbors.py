r"""Exact nearest-neighbour search over a dataset's ``(beta * z(s)) ⊕ a`` keys.

The PRDC actor loss needs, for every sampled state :math:`s`, the dataset pair
closest to :math:`(\beta z(s)) \oplus \pi(s)`. This module holds that index as a
TorchRL :class:`~torchrl.envs.Transform`, so it can be attached to a replay buffer
like :class:`~torchrl.envs.ObservationNorm` is.
"""

from __future__ import annotations

import os
import time
import weakref
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs import ObservationNorm, Transform

__all__ = ["NearestNeighborTransform", "dataset_normalizer"]

Backend = Literal["auto", "kdtree", "torch"]
KMode = Literal["kth", "mean"]

# float32 rounding unit; the brute-force backend bounds its GEMM error with it.
_F32_UNIT = 2.0**-24


def dataset_normalizer(
    observation: torch.Tensor,
    *,
    eps: float = 1e-3,
    in_keys: list[NestedKey] | None = None,
) -> ObservationNorm:
    r"""Builds the dataset's state normaliser :math:`z(s) = (s - \mu) / (\sigma + \epsilon)`.

    This is the normaliser of the official PRDC (and TD3+BC) code: the mean and the
    (population, as NumPy's ``std``) standard deviation over the whole dataset, with
    :math:`\epsilon = 10^{-3}` added to the standard deviation. The returned
    :class:`~torchrl.envs.ObservationNorm` can be shared by the actor input, the
    evaluation environment and :class:`NearestNeighborTransform`.

    Args:
        observation (torch.Tensor): all dataset observations, shape ``[N, obs_dim]``.

    Keyword Args:
        eps (float): added to the standard deviation. Defaults to ``1e-3``.
        in_keys (list of NestedKey, optional): the keys the normaliser reads when used
            as a transform. Defaults to ``["observation", ("next", "observation")]``.

    Returns:
        an :class:`~torchrl.envs.ObservationNorm` with ``standard_normal=True``.

    Examples:
        >>> obs = torch.tensor([[0.0], [2.0]])
        >>> norm = dataset_normalizer(obs)
        >>> norm.loc, norm.scale
        (tensor([1.]), tensor([1.0010]))
    """
    if observation.ndim != 2 or observation.shape[0] < 2:
        raise ValueError(
            "dataset_normalizer expects observations of shape [N, obs_dim] with N >= 2, "
            f"got {tuple(observation.shape)}."
        )
    observation = observation.to(torch.float64)
    loc = observation.mean(0)
    scale = observation.std(0, correction=0) + eps
    if in_keys is None:
        in_keys = ["observation", ("next", "observation")]
    return ObservationNorm(
        loc=loc.to(torch.float32),
        scale=scale.to(torch.float32),
        in_keys=in_keys,
        standard_normal=True,
    )


class NearestNeighborTransform(Transform):
    r"""Exact nearest neighbour of :math:`(\beta z(s)) \oplus a` in the dataset.

    The index holds one key per dataset transition,

    .. math::

        x_i = (\beta\, z(s_i)) \oplus a_i,

    with :math:`z` the dataset's state normaliser. For a query :math:`(s, a)` it
    returns the transition minimising :math:`\|(\beta z(s)) \oplus a - x_i\|_2`, and
    the paper's point-to-set distance

    .. math::

        d^\beta_\mathcal{D}(s, a) = \min_i \|(\beta z(s)) \oplus a - x_i\|_2 .

    Attach it to the buffer that holds the dataset with :meth:`attach` (or
    ``rb.append_transform(t)`` followed by :meth:`build`). Sampled batches pass through
    unchanged, unless a ``policy`` is given: then the neighbour of
    :math:`(s, \pi(s))` is written into each sampled batch under ``out_key``, so that
    :class:`~prdc_torchrl.PRDCLoss` need not search itself.

    Backends, all exact (same index as a float64 brute-force search, up to exact ties):

    - ``"kdtree"``: :class:`scipy.spatial.cKDTree` on the CPU over float64 keys, the
      paper's choice. Building costs :math:`O(N \log N)`; a query costs about
      :math:`O(M \log N)` when the query lies near the data, and grows towards
      :math:`O(N M)` far from it (early in training, or with a small ``beta``). A query
      on GPU tensors is copied to the host and back.
    - ``"torch"``: brute force on the index's device, exact. Squared distances are
      computed in float32, one matrix product per chunk of ``chunk_size`` keys, and
      only each block of 64 keys' minimum is kept. The blocks that a float32 error
      bound cannot rule out are then re-scored in float64, so ties go to the lowest
      row. Each query costs :math:`O(N M)` wherever it lies. Memory is ``12 N M``
      bytes for the keys, plus ``4 B N / 64`` bytes of block minima.
    - ``"auto"``: ``"torch"`` on CUDA. On the CPU, both the kd-tree and the scan are
      built, the scan's keys in the tree's leaf order, with each chunk's bounding box.
      A search given an upper bound on each query's distance (the state candidates
      below give one) skips the chunks whose box is farther. Each search goes to the
      tree or to the scan, whichever has cost less per query over the recent
      searches of a similar size (measured wall time). Near the data that is the
      tree; far from it, the scan (N = 1M, M = 23, one thread, 256 far queries with
      their bounds: 84 against 346 ms). Both are exact, so the choice changes the cost, not the neighbour,
      except between keys at exactly equal distances.

    **State candidates** (``state_candidates=K > 0``) skip the search for queries whose
    state is a dataset state, the case of every PRDC actor update. Building the index
    also lists, for each dataset row :math:`i`, the :math:`K` rows whose states are
    nearest to its own, and :math:`r_i = \beta \|z(s_i) - z(s_j)\|` of the nearest
    row :math:`j` left out. A key off the list is at least :math:`r_i` from any query
    :math:`(\beta z(s_i)) \oplus a`, since its state part alone is that far. So when
    the ``k``-th nearest listed key is closer than :math:`r_i` (with a float64
    rounding margin), it is the exact answer:

    .. math::

        \|q - x_j\| \ge \beta \|z(s_i) - z(s_j)\| \ge r_i
        \quad \text{for every } j \text{ off the list of } i.

    :meth:`query` uses the lists only when given each query's dataset row (``index``,
    which :class:`~torchrl.data.TensorDictReplayBuffer` writes into its samples) and
    only for rows whose state equals that row's state bit for bit; every other query,
    and every query the bound does not settle, goes to the backend. The answer is
    therefore the backend's, up to exact ties. Rows whose state repeats more than
    :math:`K` times (lineworld) have :math:`r_i = 0` and always go to the backend.
    The lists are tried in stages of growing length, :math:`K` halved while that
    leaves at least 8 (and ``k``) rows: 8, 16, then 32 rows for :math:`K = 32`, each
    certified by the state distance of the first row beyond it, and each stage only
    for the queries the previous ones did not settle. Near the data most queries stop
    at 8 rows; farther out a long list settles more of them (N = 1M, M = 23, 256
    queries, ms, near/mid: 0.83/3.22 with :math:`K = 32` in stages, 1.74/3.74 with
    all 32 rows at once, 1.16/7.14 with 16).

    Args:
        beta (float): weight of the state in the key. Large values make the search
            return the transition of the query's own state (TD3+BC); small ones let it
            borrow actions from other states.

    Keyword Args:
        normalizer (ObservationNorm, optional): the state normaliser :math:`z`, shared
            with the rest of the pipeline (see :func:`dataset_normalizer`). ``None``
            uses states as stored, e.g. when the buffer already holds normalised
            states. It must be a ``standard_normal`` normaliser.
        k (int): which neighbour to use. Defaults to ``1``.
        k_mode (str): with ``k > 1``, ``"kth"`` returns the ``k``-th nearest neighbour
            (the official code's ``query(k=[k])``) and ``"mean"`` the mean action of the
            ``k`` nearest (the paper's appendix). Defaults to ``"kth"``.
        backend (str): ``"auto"``, ``"kdtree"`` or ``"torch"``. Defaults to ``"auto"``.
        device (torch.device, optional): where the index lives. Defaults to the CPU.
        chunk_size (int, optional): keys per matrix product of the brute-force scan,
            and per box that ``"auto"`` can skip. Defaults to ``2048`` on the CPU
            (measured at N = 1M, M = 23, one thread, 256 far queries: 84 ms skipping
            boxes, against 121 at 1024 and 102 at 4096), and ``131072`` on CUDA, which is
            not measured.
        state_candidates (int): rows listed per dataset row for the shortcut above,
            at least ``k``; ``0`` turns it off. Defaults to ``0``.
        kdtree_workers (int): threads of a cKDTree query, ``-1`` for all cores. Under
            ``"auto"``, the most it may use: it also tries one thread, and uses
            whichever has cost less. Defaults to ``1``: the official code passes ``-1``,
            but scipy then starts threads at every call, which costs more than a
            256-query search near the data (measured here: 3.5 ms against 0.15 ms at
            N=10k, 2.4 ms against 0.74 ms at N=1M, M=23).
        torch_threads (int): CPU threads of the brute-force scan, ``-1`` for all
            cores; under ``"auto"`` the most it may use, as above. The caller's
            ``torch.get_num_threads()`` is restored after each search. Defaults to
            ``1``.
        observation_key (NestedKey): the state entry. Defaults to ``"observation"``.
        action_key (NestedKey): the action entry. Defaults to ``"action"``.
        index_key (NestedKey): the entry of a sampled batch holding each row's dataset
            position, handed to :meth:`query` by :meth:`forward`. Defaults to
            ``"index"``, the key :class:`~torchrl.data.TensorDictReplayBuffer` writes.
        out_key (NestedKey): where the neighbour is written into sampled batches when a
            ``policy`` is given. Defaults to ``"nn"``.
        policy (TensorDictModuleBase, optional): a deterministic policy; when given,
            each sampled batch gets ``out_key`` entries ``"action"``,
            ``"observation"``, ``"index"`` and ``"distance"`` for
            :math:`(s, \pi(s))`.

    Examples:
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> data = TensorDict(
        ...     observation=torch.tensor([[0.0], [1.0], [2.0]]),
        ...     action=torch.tensor([[-1.0], [1.0], [0.5]]),
        ...     batch_size=[3],
        ... )
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(3), batch_size=2)
        >>> _ = rb.extend(data)
        >>> nn_transform = NearestNeighborTransform(beta=10.0, backend="kdtree").attach(rb)
        >>> out = nn_transform.query(torch.tensor([[1.1]]), torch.tensor([[0.0]]))
        >>> out["index"], out["action"]
        (tensor([1]), tensor([[1.]]))
    """

    @dataclass
    class _AcceptedKeys:
        """Names of the entries the transform reads and writes.

        Attributes:
            action (NestedKey): the neighbour's action in the output of :meth:`query`.
                Defaults to ``"action"``.
            observation (NestedKey): the neighbour's (un-normalised) observation.
                Defaults to ``"observation"``.
            index (NestedKey): the neighbour's position in the dataset.
                Defaults to ``"index"``.
            distance (NestedKey): :math:`d^\\beta_\\mathcal{D}`, the distance to the
                nearest key. Defaults to ``"distance"``.
        """

        action: NestedKey = "action"
        observation: NestedKey = "observation"
        index: NestedKey = "index"
        distance: NestedKey = "distance"

    def __init__(
        self,
        beta: float,
        *,
        normalizer: ObservationNorm | None = None,
        k: int = 1,
        k_mode: KMode = "kth",
        backend: Backend = "auto",
        device: torch.device | str | None = None,
        chunk_size: int | None = None,
        state_candidates: int = 0,
        kdtree_workers: int = 1,
        torch_threads: int = 1,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        index_key: NestedKey = "index",
        out_key: NestedKey = "nn",
        policy: TensorDictModuleBase | None = None,
    ) -> None:
        super().__init__(in_keys=[observation_key, action_key], out_keys=[out_key])
        if not beta > 0:
            raise ValueError(f"{type(self).__name__}: beta must be > 0, got {beta}.")
        if k < 1:
            raise ValueError(f"{type(self).__name__}: k must be >= 1, got {k}.")
        if k_mode not in ("kth", "mean"):
            raise ValueError(
                f"{type(self).__name__}: k_mode must be 'kth' or 'mean', got {k_mode!r}."
            )
        if backend not in ("auto", "kdtree", "torch"):
            raise ValueError(
                f"{type(self).__name__}: backend must be 'auto', 'kdtree' or 'torch', "
                f"got {backend!r}."
            )
        if state_candidates < 0 or 0 < state_candidates < k:
            raise ValueError(
                f"{type(self).__name__}: state_candidates must be 0 (off) or >= k ({k}), "
                f"got {state_candidates}."
            )
        if normalizer is not None and not normalizer.standard_normal:
            raise ValueError(
                f"{type(self).__name__}: the normalizer must have standard_normal=True, "
                "i.e. compute (s - loc) / scale."
            )
        self.beta = float(beta)
        self.normalizer = normalizer
        self.k = int(k)
        self.k_mode = k_mode
        self.backend = backend
        self.index_device = torch.device(device) if device is not None else torch.device("cpu")
        if chunk_size is None:
            chunk_size = 131072 if self.index_device.type == "cuda" else 2048
        self.chunk_size = int(chunk_size)
        self.state_candidates = int(state_candidates)
        self.kdtree_workers = int(kdtree_workers)
        self.torch_threads = int(torch_threads) if torch_threads > 0 else _cpu_count()
        self.observation_key = observation_key
        self.action_key = action_key
        self.index_key = index_key
        self.out_key = out_key
        # Not registered as a submodule: the policy belongs to the caller, and owning it
        # here would copy its parameters into every state_dict that holds this transform.
        object.__setattr__(self, "policy", policy)
        self.tensor_keys = self._AcceptedKeys()
        self._source: Callable[[], Storage | TensorDictBase | None] | None = None
        self._stale = True
        self._index: _KDTreeIndex | _TorchIndex | _AdaptiveIndex | None = None
        self._shortcut: _StateCandidates | None = None
        self._observations: torch.Tensor | None = None
        self._actions: torch.Tensor | None = None

    def set_keys(self, **kwargs: NestedKey) -> NearestNeighborTransform:
        """Renames the entries of :meth:`query`'s output (see ``_AcceptedKeys``)."""
        for name, key in kwargs.items():
            if name not in self._AcceptedKeys.__dataclass_fields__:
                raise ValueError(
                    f"{type(self).__name__}: {name!r} is not a settable key; valid keys "
                    f"are {sorted(self._AcceptedKeys.__dataclass_fields__)}."
                )
            setattr(self.tensor_keys, name, key)
        return self

    # ------------------------------------------------------------------ building
    def attach(self, replay_buffer: ReplayBuffer) -> NearestNeighborTransform:
        """Appends the transform to ``replay_buffer`` and indexes its storage.

        The index is rebuilt lazily at the next query after any write to the buffer.

        Returns:
            the transform itself.
        """
        replay_buffer.append_transform(self)
        self.build(replay_buffer)
        return self

    def build(
        self, source: ReplayBuffer | Storage | TensorDictBase
    ) -> NearestNeighborTransform:
        """Indexes a replay buffer's storage, a storage, or a plain TensorDict.

        Buffers and storages are read with ``storage[0:len(storage)]``, which works for
        prebuilt storages such as those of
        :class:`~torchrl.data.datasets.D4RLExperienceReplay` that never call
        ``extend``. The source is remembered (a storage by weak reference) and re-read
        after the buffer is written to or the index parameters are loaded.

        Returns:
            the transform itself.
        """
        if isinstance(source, TensorDictBase):
            self._source = lambda: source
        else:
            storage = source.storage if isinstance(source, ReplayBuffer) else source
            if not isinstance(storage, Storage):
                raise TypeError(
                    f"{type(self).__name__}.build expects a ReplayBuffer, a Storage or a "
                    f"TensorDict, got {type(source).__name__}."
                )
            self._source = weakref.ref(storage)
        self._stale = True
        self._refresh()
        return self

    def _refresh(self) -> None:
        if not self._stale or self._source is None:
            return
        storage = self._source()
        name = type(self).__name__
        if storage is None:
            raise RuntimeError(f"{name}: the storage it indexed has been deleted.")
        if len(storage) == 0:
            raise RuntimeError(f"{name}: the data is empty, there is nothing to index.")
        self._build_from(storage[0 : len(storage)])

    def _build_from(self, data: TensorDictBase) -> None:
        name = type(self).__name__
        data = data.reshape(-1)
        observation = data.get(self.observation_key, None)
        action = data.get(self.action_key, None)
        if observation is None or action is None:
            raise KeyError(
                f"{name}: the data must hold {self.observation_key!r} and "
                f"{self.action_key!r}, found keys {list(data.keys(True, True))}."
            )
        if observation.ndim != 2 or action.ndim != 2:
            raise ValueError(
                f"{name}: expected flat observations and actions of shape [N, dim], got "
                f"{tuple(observation.shape)} and {tuple(action.shape)}."
            )
        for key, value in ((self.observation_key, observation), (self.action_key, action)):
            bad = ~torch.isfinite(value).all(-1)
            if bad.any():
                rows = bad.nonzero().squeeze(-1)[:5].tolist()
                raise ValueError(
                    f"{name}: {int(bad.sum())} dataset rows of {key!r} hold NaN or inf "
                    f"(first rows: {rows}); clean the dataset before indexing it."
                )
        if data.shape[0] < self.k:
            raise ValueError(
                f"{name}: k={self.k} neighbours requested but the dataset holds only "
                f"{data.shape[0]} transitions."
            )
        keys = self.make_keys(observation, action)
        self._observations = observation.to(self.index_device)
        self._actions = action.to(self.index_device)
        backend = self.resolved_backend()
        if backend == "kdtree":
            self._index = _KDTreeIndex(keys, self.kdtree_workers)
        elif backend == "torch":
            self._index = _TorchIndex(
                keys.to(self.index_device), self.chunk_size, self.torch_threads
            )
        else:
            self._index = _AdaptiveIndex(
                keys, self.kdtree_workers, self.chunk_size, self.torch_threads
            )
        self._shortcut = (
            _StateCandidates(
                keys.to(self.index_device), observation.shape[-1], self.state_candidates, self.k
            )
            if self.state_candidates > 0
            else None
        )
        self._stale = False

    def resolved_backend(self) -> str:
        """The backend ``"auto"`` stands for on this index's device: ``"torch"`` on
        CUDA, ``"adaptive"`` (tree or scan, per search) on the CPU."""
        if self.backend == "auto":
            return "torch" if self.index_device.type == "cuda" else "adaptive"
        return self.backend

    def __len__(self) -> int:
        self._refresh()
        return 0 if self._actions is None else self._actions.shape[0]

    def make_keys(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        r"""Returns the float64 keys :math:`(\beta z(s)) \oplus a` of a batch."""
        observation = observation.to(torch.float64)
        if self.normalizer is not None:
            loc = self.normalizer.loc.to(device=observation.device, dtype=torch.float64)
            scale = self.normalizer.scale.to(device=observation.device, dtype=torch.float64)
            observation = (observation - loc) / scale
        return torch.cat(
            [self.beta * observation, action.to(device=observation.device, dtype=torch.float64)],
            -1,
        )

    # ------------------------------------------------------------------ querying
    def query(
        self,
        observation: torch.Tensor,
        action: torch.Tensor,
        index: torch.Tensor | None = None,
    ) -> TensorDict:
        r"""Finds the neighbour of each row of :math:`(\beta z(s)) \oplus a`.

        Args:
            observation (torch.Tensor): states, shape ``[*B, obs_dim]``, un-normalised
                (the transform applies :math:`z`).
            action (torch.Tensor): actions, shape ``[*B, act_dim]``.
            index (torch.Tensor, optional): integer dataset rows, shape ``B``, whose
                states the queries' states are; with ``state_candidates``, it lets the
                search skip the backend (see the class docstring). A row whose state
                is not that dataset row's is searched in full, so a wrong index costs
                time, not exactness.

        Returns:
            a TensorDict of batch size ``B`` on the device of ``action`` with the
            neighbour's ``"action"`` (under ``k_mode="mean"``, the mean action of the
            ``k`` nearest), its ``"observation"`` and dataset ``"index"`` (the ``k``-th
            nearest under ``"kth"``, the nearest under ``"mean"``), and ``"distance"``,
            the point-to-set distance :math:`d^\beta_\mathcal{D}` to the nearest key.
            Nothing in it requires grad.
        """
        name = type(self).__name__
        if self._index is None:
            raise RuntimeError(
                f"{name}: query before the index is built; call attach(rb) or build(data) first."
            )
        self._refresh()
        batch_shape = action.shape[:-1]
        if observation.shape[:-1] != batch_shape:
            raise ValueError(
                f"{name}: observation batch {tuple(observation.shape[:-1])} does not "
                f"match action batch {tuple(batch_shape)}."
            )
        obs_dim, act_dim = self._observations.shape[-1], self._actions.shape[-1]
        if observation.shape[-1] != obs_dim or action.shape[-1] != act_dim:
            raise ValueError(
                f"{name}: query keys have widths obs={observation.shape[-1]}, "
                f"action={action.shape[-1]}, but the index holds obs={obs_dim}, "
                f"action={act_dim}."
            )
        out_device = action.device
        with torch.no_grad():
            keys = self.make_keys(
                observation.reshape(-1, obs_dim).to(self.index_device),
                action.reshape(-1, act_dim).to(self.index_device),
            )
            if not torch.isfinite(keys).all():
                raise ValueError(f"{name}: the query holds NaN or inf.")
            rows = self._dataset_rows(index, batch_shape)
            if self._shortcut is not None and rows is not None:
                distance, index = self._shortcut.search(keys, rows, self.k, self._index)
            else:
                distance, index = self._index.search(keys, self.k)
            distance, index = distance.to(self.index_device), index.to(self.index_device)
            chosen = index[:, -1]
            if self.k_mode == "mean":
                nn_action = self._actions[index].mean(1)
                chosen = index[:, 0]
            else:
                nn_action = self._actions[chosen]
            result = TensorDict(
                {
                    self.tensor_keys.action: nn_action.reshape(*batch_shape, act_dim),
                    self.tensor_keys.observation: self._observations[chosen].reshape(
                        *batch_shape, obs_dim
                    ),
                    self.tensor_keys.index: chosen.reshape(batch_shape),
                    self.tensor_keys.distance: distance[:, 0]
                    .to(action.dtype)
                    .reshape(*batch_shape, 1),
                },
                batch_size=batch_shape,
            )
        return result.to(out_device) if out_device != self.index_device else result

    def _dataset_rows(
        self, index: torch.Tensor | None, batch_shape: torch.Size
    ) -> torch.Tensor | None:
        if index is None:
            return None
        name = type(self).__name__
        if index.shape != batch_shape or index.dtype.is_floating_point or index.dtype == torch.bool:
            raise ValueError(
                f"{name}: index must hold one integer dataset row per query, shape "
                f"{tuple(batch_shape)}; got {index.dtype} of shape {tuple(index.shape)}."
            )
        rows = index.reshape(-1).to(device=self.index_device, dtype=torch.int64)
        size = self._actions.shape[0]
        if rows.numel() and (rows.min() < 0 or rows.max() >= size):
            raise ValueError(f"{name}: index holds rows outside the dataset's [0, {size}).")
        return rows

    # ------------------------------------------------------------------ transform API
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Passes a sampled batch through; with a ``policy``, adds its neighbours."""
        if self.policy is None:
            return tensordict
        with torch.no_grad():
            policy_td = self.policy(
                tensordict.select(*self.policy.in_keys, strict=False).clone(False)
            )
        tensordict.set(
            self.out_key,
            self.query(
                tensordict.get(self.observation_key),
                policy_td.get(self.action_key),
                tensordict.get(self.index_key, None),
            ),
        )
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.forward(next_tensordict)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        # ReplayBuffer.extend/add run the inverse transforms just before writing.
        self._stale = True
        return tensordict

    def get_extra_state(self) -> dict:
        """What the index needs to be rebuilt identically (the normaliser is a submodule)."""
        return {
            "beta": self.beta,
            "k": self.k,
            "k_mode": self.k_mode,
            "backend": self.backend,
            "state_candidates": self.state_candidates,
        }

    def set_extra_state(self, state: dict) -> None:
        changed = (
            state["beta"] != self.beta
            or state["k"] != self.k
            or state["k_mode"] != self.k_mode
            or state["backend"] != self.backend
            or state["state_candidates"] != self.state_candidates
        )
        self.beta = float(state["beta"])
        self.k = int(state["k"])
        self.k_mode = state["k_mode"]
        self.backend = state["backend"]
        self.state_candidates = int(state["state_candidates"])
        if changed:
            self._stale = True

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        result = super().load_state_dict(state_dict, strict=strict, assign=assign)
        # The normaliser's loc/scale may have changed, which changes every key.
        self._stale = True
        return result

    def __repr__(self) -> str:
        size = "unbuilt" if self._actions is None else f"N={self._actions.shape[0]}"
        return (
            f"{type(self).__name__}(beta={self.beta}, k={self.k}, k_mode={self.k_mode!r}, "
            f"backend={self.backend!r}, {size})"
        )


def _cpu_count() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


class _StateCandidates:
    r"""Per-row lists of the nearest dataset states, and the bounds that certify them.

    ``lists[i]``: the ``K`` rows whose state keys :math:`\beta z(s_j)` are nearest to
    row ``i``'s (``i`` among them), nearest first; ``radius[i]``: the state distance of
    the nearest row left out (``inf`` when none is). See
    :class:`NearestNeighborTransform`. ``stages``: ``(width, radius)`` pairs, widths
    8, 16, ... up to ``K`` (halving from ``K`` while at least ``max(k, 8)``), ``radius``
    the state distance of the first row beyond the list's first ``width`` rows.
    """

    # Relative float64 rounding margin of the certificate: the distances compared are
    # sums of at most a few hundred squares, each correct to about 1e-16.
    _MARGIN = 1e-12
    _BUILD_BLOCK = 65536
    # Rows of the first stage: with 32 lists, stages of 8, 16, 32 rows took 0.83 ms
    # near the data against 1.14 for 16, 32 (N = 1M, M = 23, 256 queries).
    _MIN_HEAD = 8

    def __init__(self, keys: torch.Tensor, obs_dim: int, size: int, k: int) -> None:
        from scipy.spatial import cKDTree

        n = keys.shape[0]
        self.keys = keys
        self.obs_dim = obs_dim
        states = keys[:, :obs_dim].cpu().numpy()
        widths = [size]
        while size < n and widths[0] // 2 >= max(k, self._MIN_HEAD):
            widths.insert(0, widths[0] // 2)
        if size >= n:
            lists = np.broadcast_to(np.arange(n), (n, n))
            radii = np.full((n, 1), np.inf)
        else:
            from tqdm.auto import tqdm

            tree = cKDTree(states)
            lists = np.empty((n, size), dtype=np.int32)
            radii = np.empty((n, len(widths)))
            # In blocks, so that the float64 distances of all k + 1 neighbours of all N
            # rows never exist at once; workers=-1: one pass at build time, unlike queries.
            # A minute at N = 2M: the bar shows on terminals only (disable=None).
            bar = tqdm(total=n, desc="state candidates", unit="row", disable=None, leave=False)
            with bar:
                for start in range(0, n, self._BUILD_BLOCK):
                    block = states[start : start + self._BUILD_BLOCK]
                    distance, index = tree.query(block, k=size + 1, workers=-1)
                    lists[start : start + block.shape[0]] = index[:, :size]
                    radii[start : start + block.shape[0]] = distance[:, widths]
                    bar.update(block.shape[0])
        self.lists = torch.from_numpy(np.ascontiguousarray(lists, dtype=np.int32)).to(keys.device)
        self.stages = [
            (width, torch.from_numpy(np.ascontiguousarray(radii[:, i])).to(keys.device))
            for i, width in enumerate(widths)
        ]

    @property
    def radius(self) -> torch.Tensor:
        """The state distance of the nearest row off each whole list."""
        return self.stages[-1][1]

    def search(self, queries: torch.Tensor, rows: torch.Tensor, k: int, backend):
        """The ``k`` nearest keys of each query, through the lists where certified.

        The others go to ``backend`` (the transform's index), told that their
        ``k``-th neighbour is no farther than their ``k``-th listed key (any ``k``
        dataset keys bound it), which prunes a kd-tree's search.
        """
        own_state = self.keys[rows, : self.obs_dim]
        # radius 0: the row's state repeats more than K times, nothing can be certified.
        eligible = (self.radius[rows] > 0) & (queries[:, : self.obs_dim] == own_state).all(-1)
        if not bool(eligible.any()):
            return backend.search(queries, k)
        distance = torch.empty(queries.shape[0], k, dtype=queries.dtype, device=queries.device)
        index = torch.empty(queries.shape[0], k, dtype=torch.int64, device=queries.device)
        unsettled = torch.ones_like(eligible)
        searched = unsettled.clone()  # the first stage bounds every query, eligible or not
        for width, radius in self.stages:
            sub = searched.nonzero().squeeze(-1)
            lists = self.lists[rows[sub], :width].long()
            sq = (queries[sub].unsqueeze(1) - self.keys[lists]).pow(2).sum(-1)
            sq, order = sq.sort(dim=-1, stable=True)
            distance[sub] = sq[:, :k].sqrt()
            index[sub] = lists.gather(-1, order)[:, :k]
            certified = eligible[sub] & (
                distance[sub, -1] * (1 + self._MARGIN) < radius[rows[sub]] * (1 - self._MARGIN)
            )
            unsettled[sub[certified]] = False
            searched = unsettled & eligible
            if not bool(searched.any()):
                break
        if not bool(unsettled.any()):
            return distance, index
        missing = unsettled.nonzero().squeeze(-1)
        full_d, full_i = backend.search(queries[missing], k, distance[missing, -1])
        distance[missing] = full_d.to(distance)
        index[missing] = full_i.to(index)
        return distance, index


class _KDTreeIndex:
    """scipy cKDTree over float64 keys."""

    # Queries searched per call under a bound: sorted by bound, so that each call's
    # bound (its largest) is tight for most of its queries.
    _GROUP = 64

    def __init__(self, keys: torch.Tensor, workers: int) -> None:
        from scipy.spatial import cKDTree

        self.tree = cKDTree(keys.cpu().numpy())
        self.workers = workers

    def search(
        self,
        keys: torch.Tensor,
        k: int,
        bound: torch.Tensor | None = None,
        workers: int | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The ``k`` nearest keys; ``bound``: a known upper bound on each ``k``-th
        distance; ``workers``: threads of this call (default: the index's)."""
        workers = self.workers if workers is None else workers
        keys_np = keys.cpu().numpy()
        ks = list(range(1, k + 1))
        if bound is None:
            distance, index = self.tree.query(keys_np, k=ks, workers=workers)
            return torch.from_numpy(distance), torch.from_numpy(index.astype(np.int64))
        bound_np = bound.cpu().numpy()
        distance = np.empty((keys_np.shape[0], k))
        index = np.empty((keys_np.shape[0], k), dtype=np.int64)
        order = np.argsort(bound_np)
        for start in range(0, order.shape[0], self._GROUP):
            group = order[start : start + self._GROUP]
            # Widened: the tree's own float64 distances may round past the bound.
            limit = float(bound_np[group].max()) * (1 + 1e-9) + 1e-300
            distance[group], index[group] = self.tree.query(
                keys_np[group], k=ks, workers=workers, distance_upper_bound=limit
            )
        lost = (index >= self.tree.n).any(-1)
        if lost.any():
            distance[lost], index[lost] = self.tree.query(keys_np[lost], k=ks, workers=workers)
        return torch.from_numpy(distance), torch.from_numpy(index)


class _AdaptiveIndex:
    """On the CPU: the kd-tree or the brute-force scan, on one thread or on ``workers``
    / ``threads``, whichever has cost least per query.

    All are exact; they differ in cost by orders of magnitude depending on how far the
    queries lie from the data (the tree prunes near it; the scan costs about the same
    everywhere, less within a bound), and more threads pay only for long calls (scipy
    starts its threads at every call). Costs are kept per size of call (queries in
    powers of two, :meth:`size_class`): the scan has a fixed cost per chunk, so a call
    of 7 queries costs it nearly what one of 256 does, unlike the tree (measured in
    training at N = 1M, M = 23, the queries the state candidates left: 7 queries cost
    the scan 11 ms, the tree 2 ms). Each call takes the path whose running mean cost
    per query in its size class is lowest; a class seen for the first time starts from
    the nearest measured class's estimates. Another path is measured again on a whole
    call once its estimate is ``_REFRESH`` times its cost ratio calls of that class
    old, so that a change of regime is seen while re-measuring wastes at most about
    1/``_REFRESH`` of the search time per path. (A few probe queries would be cheaper
    but misleading: at N = 1M, kd-tree calls on groups of 4 queries cost up to 1.9
    times as much per query as calls on 256.)
    """

    _REFRESH = 20
    # Weight of the past in the running mean of the path in use.
    _DECAY = 0.8
    # The scan's cost is first measured at build time on a batch of dataset keys.
    _CALIBRATION = 256
    # Calls of more queries than this share one size class.
    _LARGEST_CLASS = 8

    def __init__(self, keys: torch.Tensor, workers: int, chunk_size: int, threads: int) -> None:
        self.tree = _KDTreeIndex(keys, workers)
        # In the tree's leaf order, so that the scan can skip chunks far from a query.
        leaf_order = torch.from_numpy(self.tree.tree.indices.astype(np.int64))
        self.scan = _TorchIndex(keys, chunk_size, threads, leaf_order)
        # (backend, threads) per path; an unmeasured path has cost 0 and is tried first.
        self.paths = {"tree": (self.tree, 1), "scan": (self.scan, 1)}
        if workers != 1:
            self.paths[f"tree x{workers}"] = (self.tree, workers)
        if threads != 1:
            self.paths[f"scan x{threads}"] = (self.scan, threads)
        # Per size class: each path's cost per query, and calls since it was measured.
        self.cost: dict[int, dict[str, float]] = {}
        self.age: dict[int, dict[str, int]] = {}
        calibration = keys[: self._CALIBRATION]
        self.scan.search(calibration, 1)  # untimed: the first call pays for allocation
        for name in self.paths:
            if name.startswith("scan"):
                self._run(name, calibration, 1, None, refresh=True)

    @classmethod
    def size_class(cls, queries: int) -> int:
        """``ceil(log2(queries))``, at most ``_LARGEST_CLASS``."""
        return min(max(queries - 1, 0).bit_length(), cls._LARGEST_CLASS)

    def _class_costs(self, size_class: int) -> tuple[dict[str, float], dict[str, int]]:
        if size_class not in self.cost:
            nearest = min(self.cost, key=lambda c: abs(c - size_class), default=None)
            start = self.cost[nearest] if nearest is not None else dict.fromkeys(self.paths, 0.0)
            self.cost[size_class] = dict(start)
            self.age[size_class] = dict.fromkeys(self.paths, 0)
        return self.cost[size_class], self.age[size_class]

    def search(
        self, keys: torch.Tensor, k: int, bound: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        cost, age = self._class_costs(self.size_class(keys.shape[0]))
        best = min(cost, key=cost.get)
        for name, calls in age.items():
            if calls >= self._REFRESH * cost[name] / max(cost[best], 1e-12):
                return self._run(name, keys, k, bound, refresh=True)
        return self._run(best, keys, k, bound, refresh=False)

    def _run(self, name, keys, k, bound, refresh):
        backend, threads = self.paths[name]
        start = time.perf_counter()
        if backend is self.tree:
            result = self.tree.search(keys, k, bound, workers=threads)
        else:
            result = self.scan.search(keys, k, bound, threads=threads)
        cost, age = self._class_costs(self.size_class(keys.shape[0]))
        measured = (time.perf_counter() - start) / max(keys.shape[0], 1)
        past = cost[name]
        cost[name] = (
            measured if refresh or past == 0.0 else self._DECAY * past + (1 - self._DECAY) * measured
        )
        for other in age:
            age[other] = 0 if other == name else age[other] + 1
        return result


class _TorchIndex:
    r"""Chunked brute force: float32 products, block minima, float64 re-score; exact.

    Each key is stored in float32 as :math:`(x, \|x\|^2)` and each query as
    :math:`(-2q, 1)`, so that one matrix product gives :math:`f(x)`, the float32 value
    of :math:`\|x\|^2 - 2 q^\top x`. It differs from the exact
    :math:`g(x) = \|q - x\|^2 - \|q\|^2` by at most
    :math:`E_q = (2M + 4) u (\|q\| + \max_j \|x_j\|)^2` (:math:`u = 2^{-24}`; rounding
    of the inputs, of :math:`\|x\|^2` and of an :math:`M + 1`-term dot product). The keys
    are cut into blocks of ``_BLOCK`` rows, and only each block's minimum of :math:`f` is
    kept. If :math:`U` is the ``k``-th smallest block minimum, ``k`` keys have
    :math:`g \le U + E_q`. So every key among the exact ``k`` nearest, ties included, has
    :math:`f \le U + 2 E_q`, and lies in a block whose minimum is that small. Those
    blocks are re-scored in float64: no key is ruled out on float32 alone, and ties go
    to the lowest row.

    Given ``order``, a permutation that puts nearby keys next to each other (a kd-tree's
    leaf order), the keys are stored in that order with each chunk's bounding box. A
    search given ``bound`` (an upper bound on each query's ``k``-th distance) then skips
    the chunks whose box lies farther than the bound from the query, which cannot hold
    any of its ``k`` nearest.
    """

    # Rows per block: the scan keeps 1/_BLOCK of the distance matrix, and each query
    # re-scores a few blocks in float64.
    _BLOCK = 64
    # Float64 distances computed at once while re-scoring (bounds memory when a query
    # has many keys at its nearest distance, e.g. duplicated transitions).
    _RESCORE = 2**22
    # f of the rows that pad the last chunk: far above any real key's, and finite.
    _PAD = 1e38

    def __init__(
        self,
        keys: torch.Tensor,
        chunk_size: int,
        threads: int,
        order: torch.Tensor | None = None,
    ) -> None:
        n, width = keys.shape
        self.keys64 = keys
        self.max_norm = keys.norm(dim=-1).max()
        # Whole blocks per chunk, so that no block straddles two matrix products.
        self.chunk_size = max(self._BLOCK, chunk_size // self._BLOCK * self._BLOCK)
        self.threads = threads if keys.device.type == "cpu" else None
        self.rows = order
        ordered = keys if order is None else keys[order]
        stored = ordered.to(torch.float32)
        chunks = -(-n // self.chunk_size)
        padded = torch.zeros(chunks * self.chunk_size, width + 1, device=keys.device)
        padded[:n, :width] = stored
        padded[:n, width] = stored.pow(2).sum(-1)
        padded[n:, width] = self._PAD
        self.keys32 = padded.view(chunks, self.chunk_size, width + 1)
        self.boxes = None
        if order is not None:
            extremes = [c.aminmax(dim=0) for c in ordered.split(self.chunk_size)]
            low = torch.stack([e.min for e in extremes])
            high = torch.stack([e.max for e in extremes])
            # Rounded outwards to float32, so that the float32 boxes still contain the keys.
            low32, high32 = low.to(torch.float32), high.to(torch.float32)
            inf = torch.full_like(low32, float("inf"))
            low32 = torch.where(low32.double() > low, low32.nextafter(-inf), low32)
            high32 = torch.where(high32.double() < high, high32.nextafter(inf), high32)
            self.boxes = (low32, high32)

    def search(
        self,
        queries: torch.Tensor,
        k: int,
        bound: torch.Tensor | None = None,
        threads: int | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The ``k`` nearest keys; ``bound``: a known upper bound on each ``k``-th
        distance, used to skip chunks when the keys have a spatial order; ``threads``:
        CPU threads of this call (default: the index's)."""
        if self.threads is None:
            return self._search(queries, k, bound)
        caller_threads = torch.get_num_threads()
        torch.set_num_threads(self.threads if threads is None else threads)
        try:
            return self._search(queries, k, bound)
        finally:
            torch.set_num_threads(caller_threads)

    def _search(self, queries, k, bound):
        batch, width = queries.shape
        augmented = torch.cat(
            [-2 * queries.to(torch.float32), queries.new_ones(batch, 1, dtype=torch.float32)], -1
        )
        if bound is None or self.boxes is None:
            owners, first_blocks, minima = self._scan_all(augmented)
        else:
            owners, first_blocks, minima = self._scan_near(augmented, queries, bound)
        if k == 1:
            kth = torch.full((batch,), float("inf"), device=queries.device)
            kth = kth.scatter_reduce(0, owners, minima.amin(1), "amin")
        else:
            dense = torch.full(
                (batch, self.keys32.shape[0] * self.keys32.shape[1] // self._BLOCK),
                float("inf"), device=queries.device,
            )
            blocks = first_blocks.unsqueeze(1) + torch.arange(minima.shape[1], device=queries.device)
            dense[owners.unsqueeze(1), blocks] = minima
            kth = dense.topk(k, 1, largest=False).values[:, -1]
        error = (2 * width + 4) * _F32_UNIT * (queries.norm(dim=-1) + self.max_norm).pow(2)
        limit = kth.to(torch.float64) + 2 * error
        # Rounded up to float32, so that the float32 comparison keeps every block <= limit.
        limit32 = (limit + limit.abs() * 1e-6 + 1e-30).to(torch.float32)
        pair, block = (minima <= limit32[owners].unsqueeze(1)).nonzero(as_tuple=True)
        return self._rescore(queries, first_blocks[pair] + block, owners[pair], k)

    def _scan_all(self, augmented):
        """Every chunk against every query: ``(owners, first blocks, minima)`` per pair."""
        batch = augmented.shape[0]
        chunks, size, _ = self.keys32.shape
        per_chunk = size // self._BLOCK
        minima = torch.empty(chunks, batch, per_chunk, device=augmented.device)
        for chunk in range(chunks):
            f = torch.mm(augmented, self.keys32[chunk].T)
            torch.amin(f.view(batch, per_chunk, self._BLOCK), -1, out=minima[chunk])
        owners = torch.arange(batch, device=augmented.device).repeat(chunks)
        first_blocks = torch.arange(chunks, device=augmented.device).repeat_interleave(batch)
        return owners, first_blocks * per_chunk, minima.view(chunks * batch, per_chunk)

    def _scan_near(self, augmented, queries, bound):
        """Only the chunks whose box lies within each query's ``bound``."""
        low, high = self.boxes
        q32 = queries.to(torch.float32)
        gap = (low.unsqueeze(1) - q32).clamp(min=0) + (q32 - high.unsqueeze(1)).clamp(min=0)
        # Slack for the float32 box distance (relative and absolute, far above its error).
        slack = 1e-5 * (1 + queries.norm(dim=-1) + self.max_norm)
        reach = (bound * (1 + 1e-5) + slack).to(torch.float32)
        chunk_of, owners = (gap.pow(2).sum(-1) <= reach.pow(2)).nonzero(as_tuple=True)
        counts = torch.bincount(chunk_of, minlength=self.keys32.shape[0]).tolist()
        per_chunk = self.keys32.shape[1] // self._BLOCK
        minima = torch.empty(owners.shape[0], per_chunk, device=augmented.device)
        start = 0
        for chunk, count in enumerate(counts):
            if count:
                f = torch.mm(augmented[owners[start : start + count]], self.keys32[chunk].T)
                torch.amin(f.view(count, per_chunk, self._BLOCK), -1, out=minima[start : start + count])
                start += count
        return owners, chunk_of * per_chunk, minima

    def _rescore(
        self, queries: torch.Tensor, blocks: torch.Tensor, owners: torch.Tensor, k: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The ``k`` nearest of each query among the keys of its ``(block, owner)`` pairs.

        A running top-``k`` per query is merged with each slice of pairs by three
        stable sorts (row, distance, query), so that equal distances go to the lowest
        row.
        """
        n, width = self.keys64.shape
        batch, device = queries.shape[0], queries.device
        offsets = torch.arange(self._BLOCK, device=device)
        best_d = torch.full((batch, k), float("inf"), dtype=torch.float64, device=device)
        best_i = torch.full((batch, k), n, dtype=torch.long, device=device)
        best_o = torch.arange(batch, device=device).repeat_interleave(k)
        step = max(1, self._RESCORE // (self._BLOCK * width))
        for start in range(0, blocks.shape[0], step):
            stored = blocks[start : start + step].unsqueeze(1) * self._BLOCK + offsets
            owner = owners[start : start + step]
            valid = stored < n  # rows that pad the last chunk
            stored = stored.clamp(max=n - 1)
            rows = stored if self.rows is None else self.rows[stored]
            d = (queries[owner].unsqueeze(1) - self.keys64[rows]).pow(2).sum(-1)
            d = d.masked_fill(~valid, float("inf"))
            rows = rows.masked_fill(~valid, n)
            dist = torch.cat([best_d.view(-1), d.view(-1)])
            index = torch.cat([best_i.view(-1), rows.view(-1)])
            owner = torch.cat([best_o, owner.repeat_interleave(self._BLOCK)])
            order = index.argsort(stable=True)
            order = order[dist[order].argsort(stable=True)]
            order = order[owner[order].argsort(stable=True)]
            counts = torch.bincount(owner, minlength=batch)
            first = counts.cumsum(0) - counts
            pick = order[(first.unsqueeze(1) + torch.arange(k, device=device)).view(-1)]
            best_d, best_i = dist[pick].view(batch, k), index[pick].view(batch, k)
        return best_d.sqrt(), best_i
