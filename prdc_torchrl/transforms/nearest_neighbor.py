r"""Exact nearest-neighbour search over a dataset's ``(beta * z(s)) ⊕ a`` keys.

The PRDC actor loss needs, for every sampled state :math:`s`, the dataset pair
closest to :math:`(\beta z(s)) \oplus \pi(s)`. :class:`NearestNeighborTransform` holds
that index as a TorchRL :class:`~torchrl.envs.Transform` attached to the replay
buffer that holds the dataset, so that the index follows the buffer's writes.
"""

from __future__ import annotations

import os
import weakref
from dataclasses import dataclass
from typing import Callable, Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs import ObservationNorm, Transform

from prdc_torchrl.transforms._search import ENGINES, ExactIndex

__all__ = ["NearestNeighborTransform"]

Backend = Literal["auto", "kdtree", "torch", "adaptive"]
KMode = Literal["kth", "mean"]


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

    Attach it to the buffer that holds the dataset with :meth:`attach`: the index is
    built from the buffer's storage and rebuilt, lazily, after the buffer is written
    to. Sampled batches pass through unchanged; :class:`~prdc_torchrl.PRDCLoss`
    calls :meth:`query`.

    The search is exact, and its answer does not depend on the backend: neighbours
    are ordered by (distance, dataset row), with one float64 distance shared by
    every engine, so exact ties go to the lowest row whichever engine ran. Rows
    with identical keys are indexed once. Backends:

    - ``"kdtree"``: :class:`scipy.spatial.cKDTree` on the CPU, the paper's choice.
      A query costs about :math:`O(M \log N)` near the data and grows towards
      :math:`O(N M)` far from it (early in training, or with a small ``beta``). A
      query on GPU tensors is copied to the host and back.
    - ``"torch"``: brute force on the index's device: float32 matrix products per
      chunk of ``chunk_size`` keys, then a float64 re-score of every block of keys
      that the float32 error bound cannot rule out. Each query costs :math:`O(N M)`
      wherever it lies; memory is ``12 N M`` bytes for the keys.
    - ``"adaptive"`` (CPU): both, the scan's keys in the tree's leaf order with each
      chunk's bounding box, so that a search given an upper bound on each query's
      distance skips the chunks farther than it. Each search goes to whichever has
      cost less per query over the recent searches of a similar size.
    - ``"auto"``: ``"torch"`` on CUDA, ``"adaptive"`` on the CPU.

    **State candidates** (``state_candidates=K > 0``) answer most queries whose
    state is a dataset state (every PRDC actor update) without the backend: the
    index also lists, for each dataset row, the :math:`K` rows with the nearest
    states, and a key off that list is farther than the state distance of the
    nearest row left out, which certifies the listed answer when it is nearer
    (proof in :mod:`prdc_torchrl.transforms._search.state_candidates`). :meth:`query`
    uses them when given each query's dataset row (``index``, which
    :class:`~torchrl.data.TensorDictReplayBuffer` writes into its samples) and only
    for rows whose state equals that row's state bit for bit; every other query
    goes to the backend. Rows whose state repeats more than :math:`K` times
    (lineworld) are never certified. The lists cost :math:`4 N K` bytes and are
    built (or read from ``cache_dir``) in a background thread at the lowest CPU
    priority, so that training starts at once and keeps its CPU; the rows built so far serve at once, the others go to the
    backend (:meth:`wait` blocks until all are built). ``benchmarks/README.md`` has
    the measured trade-off.

    Args:
        beta (float): weight of the state in the key. Large values make the search
            return the transition of the query's own state (TD3+BC); small ones let it
            borrow actions from other states.

    Keyword Args:
        normalizer (ObservationNorm, optional): the state normaliser :math:`z`, shared
            with the rest of the pipeline (see :func:`~prdc_torchrl.dataset_normalizer`).
            ``None`` uses states as stored. It must be a ``standard_normal`` one.
        k (int): which neighbour to use. Defaults to ``1``.
        k_mode (str): with ``k > 1``, ``"kth"`` returns the ``k``-th nearest neighbour
            (the official code's ``query(k=[k])``) and ``"mean"`` the mean action of the
            ``k`` nearest (the paper's appendix). Defaults to ``"kth"``.
        backend (str): ``"auto"``, ``"kdtree"``, ``"torch"`` or ``"adaptive"``.
            Defaults to ``"auto"``.
        device (torch.device, optional): where the index lives. Defaults to the CPU.
        chunk_size (int, optional): keys per matrix product of the brute-force scan,
            and per box that ``"adaptive"`` can skip. Defaults to ``2048`` on the CPU
            (``benchmarks/query_backends.py``) and ``131072`` on CUDA (not measured).
        state_candidates (int): rows listed per dataset row, at least ``k``; ``0``
            turns them off. Defaults to ``32`` (``benchmarks/query_backends.py``).
        kdtree_workers (int): threads of a cKDTree query, ``-1`` for all cores. Defaults to
            ``1``: the official code passes ``-1``, but scipy then starts threads at
            every call, which costs more than a search near the data.
        torch_threads (int): CPU threads of the brute-force scan, ``-1`` for all
            cores. The caller's
            ``torch.get_num_threads()`` is restored after each search. Defaults to
            ``1``.
        cache_dir (str or path, optional): a directory that keeps the state-candidate
            lists between runs, keyed by the normalised states they were built from
            and verified against them before use (:mod:`prdc_torchrl.transforms._search.cache`):
            they do not depend on ``beta``, so every run of a sweep over seeds and
            ``beta`` on one dataset builds them once. ``None`` (the default) builds
            them at every build.
        observation_key (NestedKey): the state entry of the data. Defaults to
            ``"observation"``.
        action_key (NestedKey): the action entry of the data. Defaults to ``"action"``.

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
        """Names of the entries of :meth:`query`'s output.

        Attributes:
            action (NestedKey): the neighbour's action. Defaults to ``"action"``.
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
        state_candidates: int = 32,
        kdtree_workers: int = 1,
        torch_threads: int = 1,
        cache_dir: str | os.PathLike | None = None,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
    ) -> None:
        super().__init__(in_keys=[observation_key, action_key], out_keys=[])
        name = type(self).__name__
        if not beta > 0:
            raise ValueError(f"{name}: beta must be > 0, got {beta}.")
        if k < 1:
            raise ValueError(f"{name}: k must be >= 1, got {k}.")
        if k_mode not in ("kth", "mean"):
            raise ValueError(f"{name}: k_mode must be 'kth' or 'mean', got {k_mode!r}.")
        if backend not in ("auto", *ENGINES):
            raise ValueError(
                f"{name}: backend must be one of {('auto', *ENGINES)}, got {backend!r}."
            )
        if state_candidates < 0 or 0 < state_candidates < k:
            raise ValueError(
                f"{name}: state_candidates must be 0 (off) or >= k ({k}), "
                f"got {state_candidates}."
            )
        if normalizer is not None and not normalizer.standard_normal:
            raise ValueError(
                f"{name}: the normalizer must have standard_normal=True, "
                "i.e. compute (s - loc) / scale."
            )
        self.beta = float(beta)
        self.normalizer = normalizer
        self.k = int(k)
        self.k_mode = k_mode
        self.backend = backend
        self.index_device = torch.device(device) if device is not None else torch.device("cpu")
        if backend == "adaptive" and self.index_device.type != "cpu":
            raise ValueError(f"{name}: the adaptive backend runs on the CPU only.")
        if chunk_size is None:
            chunk_size = 131072 if self.index_device.type == "cuda" else 2048
        self.chunk_size = int(chunk_size)
        self.state_candidates = int(state_candidates)
        self.kdtree_workers = int(kdtree_workers)
        self.torch_threads = int(torch_threads) if torch_threads > 0 else _cpu_count()
        self.cache_dir = cache_dir
        self.observation_key = observation_key
        self.action_key = action_key
        self.tensor_keys = self._AcceptedKeys()
        self._source: Callable[[], Storage | TensorDictBase | None] | None = None
        self._stale = True
        self._index: ExactIndex | None = None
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
            # The extremes are NaN or infinite when any value is, and cost no temporary
            # of the data's size (isfinite's does, several times the data's bytes).
            if value.numel() == 0 or bool(torch.stack(value.aminmax()).isfinite().all()):
                continue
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
        self._observations = observation.to(self.index_device)
        self._actions = action.to(self.index_device)
        keys, states = self._keys(self._observations, self._actions, bool(self.state_candidates))
        if self._index is not None:
            self._index.close()
        self._index = ExactIndex(
            keys,
            states,
            self.beta,
            engine=self.resolved_backend(),
            k=self.k,
            state_candidates=self.state_candidates,
            workers=self.kdtree_workers,
            threads=self.torch_threads,
            chunk_size=self.chunk_size,
            cache_dir=self.cache_dir,
        )
        self._stale = False

    def resolved_backend(self) -> str:
        """The backend that runs: ``"auto"`` is ``"torch"`` on CUDA, ``"adaptive"``
        on the CPU; any other choice is itself."""
        if self.backend == "auto":
            return "torch" if self.index_device.type == "cuda" else "adaptive"
        return self.backend

    def __len__(self) -> int:
        self._refresh()
        return 0 if self._actions is None else self._actions.shape[0]

    def make_keys(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        r"""Returns the float64 keys :math:`(\beta z(s)) \oplus a` of a batch."""
        return self._keys(observation, action, with_states=False)[0]

    def _keys(
        self, observation: torch.Tensor, action: torch.Tensor, with_states: bool
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The keys, and the normalised states :math:`z(s)` if ``with_states``, computed
        in the keys' one array, so that the whole dataset's costs no other float64 copy."""
        obs_dim = observation.shape[-1]
        keys = torch.empty(
            *observation.shape[:-1], obs_dim + action.shape[-1], dtype=torch.float64,
            device=observation.device,
        )
        state = keys[..., :obs_dim]
        state.copy_(observation)
        if self.normalizer is not None:
            state.sub_(self.normalizer.loc.to(keys))
            state.div_(self.normalizer.scale.to(keys))
        states = state.clone() if with_states else None
        state.mul_(self.beta)
        keys[..., obs_dim:].copy_(action)
        return keys, states

    def wait(self) -> NearestNeighborTransform:
        """Blocks until the state-candidate lists, built in the background, are in
        place. Searches never need to wait (their answers are the same either way);
        a benchmark that times the searches with the lists does.

        Returns:
            the transform itself.
        """
        self._refresh()
        if self._index is not None:
            self._index.wait()
        return self

    @property
    def cache_status(self) -> str | None:
        """Where the state-candidate lists came from at the last build: ``"hit"`` (the
        cache), else why they were built (``"missing"``, ``"stale (...)"``);
        ``"building"`` until that is known; ``None`` without a cache or lists."""
        index = self._index
        return None if index is None or index.candidates is None else index.candidates.cache_status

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
            distance, found = self._index.search(keys, self.k, rows)
            chosen = found[:, -1]
            if self.k_mode == "mean":
                nn_action = self._actions[found].mean(1)
                chosen = found[:, 0]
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
        """Passes a sampled batch through: the loss queries the index itself."""
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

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
        changed = any(state[name] != value for name, value in self.get_extra_state().items())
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
