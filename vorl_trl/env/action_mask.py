"""Feasible random actions wherever TorchRL copies the env's action spec.

TorchRL draws random actions from a copy of the action spec: `TransformedEnv` and
`RandomPolicy` (a collector's `policy=None`) clone it, `SerialEnv` / `ParallelEnv` expand the
spec of a throw-away metadata env in the parent process. A plain `Categorical` mask is copied
with it and goes stale at the next step. Two pieces keep the draws feasible:

* `LiveMaskCategorical`: a `Categorical` whose clones share one mask holder with the env's own
  spec, so `TransformedEnv` and `RandomPolicy` read the mask of the current state;
* where no live holder can exist (a batched env's expanded spec lives in the parent, the worlds
  in the workers), `rand_action(tensordict)` and `RandomPolicy(tensordict)` draw from the mask
  that the tensordict carries (`mask_key` of the spec, e.g. ("agents", "action_mask")).
  `install()` adds that to `EnvBase.rand_action` and `RandomPolicy.__call__`; it only acts on
  `LiveMaskCategorical` leaves that hold no mask, every other spec draws as before.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs import EnvBase
from torchrl.modules import RandomPolicy


class _Holder:
    """The mask shared by a spec and its clones (`value`: [*shape, n] bool or None)."""

    __slots__ = ("value",)

    def __init__(self, value: torch.Tensor | None = None):
        self.value = value


class LiveMaskCategorical(Categorical):
    """`Categorical` whose mask is shared with its clones (`live=True`), and which names the
    observation key that carries the mask (`mask_key`), so a copy of the spec can draw from the
    current state. Shape-changing copies (expand, index, reshape) keep `mask_key` and drop the
    live link (their shape no longer matches the env's mask)."""

    def __init__(
        self,
        n: int,
        shape: torch.Size | tuple | None = None,
        device=None,
        dtype: torch.dtype = torch.long,
        mask: torch.Tensor | None = None,
        mask_key: tuple[str, ...] | str | None = None,
        live: bool = False,
        _holder: _Holder | None = None,
    ):
        self._holder = None
        self._static_mask = None
        self.mask_key = mask_key
        super().__init__(n, shape=shape, device=device, dtype=dtype, mask=mask)
        if _holder is not None:
            self._holder = _holder
        elif live:
            self._holder = _Holder(self._static_mask)

    @property
    def mask(self) -> torch.Tensor | None:
        holder = self.__dict__.get("_holder")
        return holder.value if holder is not None else self.__dict__.get("_static_mask")

    @mask.setter
    def mask(self, value: torch.Tensor | None) -> None:
        holder = self.__dict__.get("_holder")
        if holder is not None:
            holder.value = value
        else:
            self.__dict__["_static_mask"] = value

    @property
    def is_live(self) -> bool:
        """Whether this spec reads the mask shared with the env's own spec."""
        return self._holder is not None

    def _copy(self, out: Categorical) -> Categorical:
        out.mask_key = self.mask_key
        return out

    def clone(self) -> LiveMaskCategorical:
        if self._holder is not None:
            return type(self)(
                self.space.n, self.shape, self.device, self.dtype,
                mask_key=self.mask_key, _holder=self._holder,
            )  # fmt: skip
        return self._copy(super().clone())

    def to(self, dest) -> LiveMaskCategorical:
        # a copy on another device holds no mask (as `Categorical.to`): draws then read the
        # mask of the tensordict
        out = super().to(dest)
        return self if out is self else self._copy(out)

    def expand(self, *shape):
        return self._copy(super().expand(*shape))

    def _reshape(self, shape):
        return self._copy(super()._reshape(shape))

    def _unflatten(self, dim, sizes):
        return self._copy(super()._unflatten(dim, sizes))

    def squeeze(self, dim=None):
        return self._copy(super().squeeze(dim))

    def unsqueeze(self, dim: int):
        return self._copy(super().unsqueeze(dim))

    def unbind(self, dim: int = 0):
        return tuple(self._copy(s) for s in super().unbind(dim))

    def __getitem__(self, idx):
        return self._copy(super().__getitem__(idx))


def feasible_draw(mask: torch.Tensor, fallback: torch.Tensor) -> torch.Tensor:
    """One uniform draw per row of `mask` [..., n] (bool) among its True entries: [...] of
    `fallback`'s dtype; rows with no True entry (zero-filled data) keep `fallback`."""
    flat = mask.reshape(-1, mask.shape[-1])
    any_ = flat.any(-1)  # [M]
    draw = torch.multinomial((flat | ~any_.unsqueeze(-1)).float(), 1).squeeze(-1)
    draw = torch.where(any_, draw, fallback.reshape(-1).to(draw.device))
    return draw.reshape(mask.shape[:-1]).to(fallback.dtype)


def redraw_from_masks(spec: Composite, tensordict: TensorDictBase, out: TensorDictBase) -> None:
    """For every `LiveMaskCategorical` leaf of `spec` that holds no mask (a batched env's
    expanded copy) and whose `mask_key` is in `tensordict`, replace the action in `out` by a
    draw from that mask (in place). A leaf with a mask (live, or kept current by an `ActionMask`
    transform) has drawn from it already."""
    for key, leaf in spec.items(True, True):
        if not _maskless(leaf):
            continue
        mask = tensordict.get(leaf.mask_key, None)
        action = out.get(key, None)
        if mask is None or action is None or mask.shape[:-1] != action.shape:
            continue
        out.set(key, feasible_draw(mask.to(action.device, torch.bool), action))


def _maskless(leaf) -> bool:
    return isinstance(leaf, LiveMaskCategorical) and leaf.mask is None and leaf.mask_key is not None


def _needs_redraw(spec) -> bool:
    return isinstance(spec, Composite) and any(_maskless(s) for s in spec.values(True, True))


# the originals (also when this module is imported again after `install`)
_base_rand_action = getattr(EnvBase.rand_action, "vorl_base", EnvBase.rand_action)
_base_random_policy_call = getattr(RandomPolicy.__call__, "vorl_base", RandomPolicy.__call__)


def _rand_action(self, tensordict: TensorDictBase | None = None):
    out = _base_rand_action(self, tensordict)
    if tensordict is not None:
        spec = self.input_spec["full_action_spec"]
        if _needs_redraw(spec):
            redraw_from_masks(spec, tensordict, out)
    return out


def _random_policy_call(self, td: TensorDictBase) -> TensorDictBase:
    out = _base_random_policy_call(self, td)
    if _needs_redraw(self.action_spec):
        redraw_from_masks(self.action_spec, td, out)
    return out


_rand_action.__doc__ = _base_rand_action.__doc__
_rand_action.vorl_base = _base_rand_action
_random_policy_call.vorl_base = _base_random_policy_call


def install() -> None:
    """Make `EnvBase.rand_action(td)` and `RandomPolicy(td)` draw from the mask carried by the
    tensordict for specs holding a `LiveMaskCategorical` (idempotent; other specs unchanged)."""
    EnvBase.rand_action = _rand_action
    RandomPolicy.__call__ = _random_policy_call
