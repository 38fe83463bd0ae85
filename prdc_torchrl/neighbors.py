r"""Exact nearest-neighbour search over a dataset's ``(beta * z(s)) ⊕ a`` keys.

The PRDC actor loss needs, for every sampled state :math:`s`, the dataset pair
closest to :math:`(\beta z(s)) \oplus \pi(s)`. This module holds that index as a
TorchRL :class:`~torchrl.envs.Transform`, so it can be attached to a replay buffer
like :class:`~torchrl.envs.ObservationNorm` is.
"""

from __future__ import annotations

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
    - ``"torch"``: brute force on the index's device. Squared distances are computed in
      float32 as one matrix product per chunk of ``chunk_size`` keys, keeping a running
      top-``candidates``; the candidates are then re-scored in float64. A query whose
      float32 error bound cannot rule out a missed neighbour is recomputed in float64
      over the whole dataset, so the result is always exact. Each query costs
      :math:`O(N M)` regardless of where it lies; memory is ``12 N M`` bytes for the
      keys plus ``4 B * chunk_size`` bytes of scratch.
    - ``"auto"``: ``"torch"`` when the index lives on a CUDA device, else ``"kdtree"``.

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
        chunk_size (int): keys per matrix product of the ``"torch"`` backend.
            Defaults to ``131072``.
        candidates (int): candidates per query re-scored in float64 by the ``"torch"``
            backend, at least ``k``. Defaults to ``32``.
        state_candidates (int): rows listed per dataset row for the shortcut above,
            at least ``k``; ``0`` turns it off. Defaults to ``0``.
        kdtree_workers (int): threads of a cKDTree query, ``-1`` for all cores.
            Defaults to ``1``: the official code passes ``-1``, but scipy then starts
            threads at every call, which costs more than a 256-query search near the
            data (measured here: 3.5 ms against 0.15 ms at N=10k, 2.4 ms against
            0.74 ms at N=1M, M=23).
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
        chunk_size: int = 131072,
        candidates: int = 32,
        state_candidates: int = 0,
        kdtree_workers: int = 1,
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
        if candidates < k:
            raise ValueError(
                f"{type(self).__name__}: candidates ({candidates}) must be >= k ({k})."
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
        self.chunk_size = int(chunk_size)
        self.candidates = int(candidates)
        self.state_candidates = int(state_candidates)
        self.kdtree_workers = int(kdtree_workers)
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
        self._index: _KDTreeIndex | _TorchIndex | None = None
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
        if self.resolved_backend() == "kdtree":
            self._index = _KDTreeIndex(keys, self.kdtree_workers)
        else:
            self._index = _TorchIndex(
                keys.to(self.index_device), self.chunk_size, self.candidates
            )
        self._shortcut = (
            _StateCandidates(keys.to(self.index_device), observation.shape[-1], self.state_candidates)
            if self.state_candidates > 0
            else None
        )
        self._stale = False

    def resolved_backend(self) -> str:
        """The backend ``"auto"`` stands for on this index's device."""
        if self.backend == "auto":
            return "torch" if self.index_device.type == "cuda" else "kdtree"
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


class _StateCandidates:
    r"""Per-row lists of the nearest dataset states, and the bound that certifies them.

    ``lists[i]``: the ``K`` rows whose state keys :math:`\beta z(s_j)` are nearest to
    row ``i``'s (``i`` among them); ``radius[i]``: the state distance of the nearest
    row left out (``inf`` when none is). See :class:`NearestNeighborTransform`.
    """

    # Relative float64 rounding margin of the certificate: the distances compared are
    # sums of at most a few hundred squares, each correct to about 1e-16.
    _MARGIN = 1e-12
    _BUILD_BLOCK = 65536

    def __init__(self, keys: torch.Tensor, obs_dim: int, size: int) -> None:
        from scipy.spatial import cKDTree

        n = keys.shape[0]
        self.keys = keys
        self.obs_dim = obs_dim
        states = keys[:, :obs_dim].cpu().numpy()
        if size >= n:
            lists = np.broadcast_to(np.arange(n), (n, n))
            radius = np.full(n, np.inf)
        else:
            from tqdm.auto import tqdm

            tree = cKDTree(states)
            lists = np.empty((n, size), dtype=np.int32)
            radius = np.empty(n)
            # In blocks, so that the float64 distances of all k + 1 neighbours of all N
            # rows never exist at once; workers=-1: one pass at build time, unlike queries.
            # A minute at N = 2M: the bar shows on terminals only (disable=None).
            bar = tqdm(total=n, desc="state candidates", unit="row", disable=None, leave=False)
            with bar:
                for start in range(0, n, self._BUILD_BLOCK):
                    block = states[start : start + self._BUILD_BLOCK]
                    distance, index = tree.query(block, k=size + 1, workers=-1)
                    lists[start : start + block.shape[0]] = index[:, :size]
                    radius[start : start + block.shape[0]] = distance[:, size]
                    bar.update(block.shape[0])
        self.lists = torch.from_numpy(np.ascontiguousarray(lists, dtype=np.int32)).to(keys.device)
        self.radius = torch.from_numpy(radius).to(keys.device)

    def search(self, queries: torch.Tensor, rows: torch.Tensor, k: int, backend):
        """The ``k`` nearest keys of each query, through the lists where certified.

        The others go to ``backend`` (the transform's index); a kd-tree is told that
        their ``k``-th neighbour is no farther than their ``k``-th listed key (any ``k``
        dataset keys bound it), which prunes its search.
        """
        own_state = self.keys[rows, : self.obs_dim]
        # radius 0: the row's state repeats more than K times, nothing can be certified.
        radius = self.radius[rows]
        eligible = (radius > 0) & (queries[:, : self.obs_dim] == own_state).all(-1)
        if not bool(eligible.any()):
            return backend.search(queries, k)
        lists = self.lists[rows].long()
        sq = (queries.unsqueeze(1) - self.keys[lists]).pow(2).sum(-1)
        sq, order = sq.sort(dim=-1, stable=True)
        index = lists.gather(-1, order)[:, :k]
        distance = sq[:, :k].sqrt()
        certified = eligible & (
            distance[:, -1] * (1 + self._MARGIN) < radius * (1 - self._MARGIN)
        )
        if bool(certified.all()):
            return distance, index
        missing = (~certified).nonzero().squeeze(-1)
        if isinstance(backend, _KDTreeIndex):
            full_d, full_i = backend.search_within(queries[missing], k, distance[missing, -1])
        else:
            full_d, full_i = backend.search(queries[missing], k)
        distance[missing] = full_d.to(distance)
        index[missing] = full_i.to(index)
        return distance, index


class _KDTreeIndex:
    """scipy cKDTree over float64 keys."""

    def __init__(self, keys: torch.Tensor, workers: int) -> None:
        from scipy.spatial import cKDTree

        self.tree = cKDTree(keys.cpu().numpy())
        self.workers = workers

    def search(self, keys: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        distance, index = self.tree.query(
            keys.cpu().numpy(), k=list(range(1, k + 1)), workers=self.workers
        )
        return torch.from_numpy(distance), torch.from_numpy(index.astype(np.int64))

    # Queries searched per call of search_within: sorted by bound, so that each call's
    # bound (its largest) is tight for most of its queries.
    _GROUP = 64

    def search_within(
        self, keys: torch.Tensor, k: int, bound: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`search`, for queries whose ``k``-th neighbour is known to lie within ``bound``."""
        keys_np, bound_np = keys.cpu().numpy(), bound.cpu().numpy()
        distance = np.empty((keys_np.shape[0], k))
        index = np.empty((keys_np.shape[0], k), dtype=np.int64)
        order = np.argsort(bound_np)
        for start in range(0, order.shape[0], self._GROUP):
            group = order[start : start + self._GROUP]
            # Widened: the tree's own float64 distances may round past the bound.
            limit = float(bound_np[group].max()) * (1 + 1e-9) + 1e-300
            d, i = self.tree.query(
                keys_np[group], k=list(range(1, k + 1)), workers=self.workers,
                distance_upper_bound=limit,
            )
            distance[group], index[group] = d, i
        lost = (index >= self.tree.n).any(-1)
        if lost.any():
            d, i = self.tree.query(keys_np[lost], k=list(range(1, k + 1)), workers=self.workers)
            distance[lost], index[lost] = d, i
        return torch.from_numpy(distance), torch.from_numpy(index)


class _TorchIndex:
    r"""Chunked brute force: float32 GEMM, float64 re-score, certified exact.

    For a key :math:`x` and query :math:`q` the float32 value of
    :math:`\|q\|^2 - 2 q^\top x + \|x\|^2` differs from the exact squared distance by
    at most about :math:`(M + 4) u (\|q\| + \|x\|)^2` (:math:`u = 2^{-24}`), the
    rounding of the keys to float32 included. A query is exact when its ``k``-th
    float64 distance among the candidates is below every excluded key's float32
    distance minus that bound; otherwise it is recomputed in float64.
    """

    def __init__(self, keys: torch.Tensor, chunk_size: int, candidates: int) -> None:
        self.keys64 = keys
        self.keys32 = keys.to(torch.float32)
        self.sq_norms32 = self.keys32.pow(2).sum(-1)
        self.max_norm = keys.norm(dim=-1).max()
        self.chunk_size = chunk_size
        self.candidates = min(candidates, keys.shape[0])

    def search(self, queries: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        queries32 = queries.to(torch.float32)
        q_sq = queries32.pow(2).sum(-1, keepdim=True)
        best_d: torch.Tensor | None = None
        best_i: torch.Tensor | None = None
        n = self.keys32.shape[0]
        for start in range(0, n, self.chunk_size):
            stop = min(start + self.chunk_size, n)
            d32 = torch.addmm(
                self.sq_norms32[start:stop].unsqueeze(0) + q_sq,
                queries32,
                self.keys32[start:stop].T,
                alpha=-2.0,
            )
            c = min(self.candidates, stop - start)
            d, i = d32.topk(c, dim=-1, largest=False)
            i = i + start
            if best_d is not None:
                d, i = torch.cat([best_d, d], -1), torch.cat([best_i, i], -1)
                d, pos = d.topk(min(self.candidates, d.shape[-1]), dim=-1, largest=False)
                i = i.gather(-1, pos)
            best_d, best_i = d, i
        exact_sq = (queries.unsqueeze(1) - self.keys64[best_i]).pow(2).sum(-1)
        exact_sq, order = exact_sq.sort(dim=-1, stable=True)
        best_i = best_i.gather(-1, order)
        if best_i.shape[-1] < n:
            # Every excluded key has a float32 distance >= the largest kept one.
            threshold = best_d[:, -1].to(torch.float64)
            width = queries.shape[-1]
            bound = (width + 4) * _F32_UNIT * (queries.norm(dim=-1) + self.max_norm).pow(2)
            uncertain = exact_sq[:, k - 1] >= threshold - 2 * bound
            if uncertain.any():
                rows = uncertain.nonzero().squeeze(-1)
                full_d, full_i = self._float64_search(queries[rows], k)
                exact_sq = exact_sq[:, :k].clone()
                best_i = best_i[:, :k].clone()
                exact_sq[rows] = full_d
                best_i[rows] = full_i
        return exact_sq[:, :k].sqrt(), best_i[:, :k]

    def _float64_search(
        self, queries: torch.Tensor, k: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        best_d: torch.Tensor | None = None
        best_i: torch.Tensor | None = None
        n, width = self.keys64.shape
        # The exact differences need rows * queries * width float64 scratch: cap it.
        rows_per_chunk = max(1, 2**24 // (queries.shape[0] * width))
        for start in range(0, n, rows_per_chunk):
            stop = min(start + rows_per_chunk, n)
            d = (queries.unsqueeze(1) - self.keys64[start:stop].unsqueeze(0)).pow(2).sum(-1)
            i = torch.arange(start, stop, device=d.device).expand_as(d)
            if best_d is not None:
                d, i = torch.cat([best_d, d], -1), torch.cat([best_i, i], -1)
            d, pos = d.sort(dim=-1, stable=True)
            best_d, best_i = d[:, :k], i.gather(-1, pos[:, :k])
        return best_d, best_i
