"""Adam on one flat buffer per network: torch's for-loop Adam, bit for bit, in ~10 tensor ops a step."""

from __future__ import annotations

import torch

__all__ = ["FlatAdam"]


class FlatAdam(torch.optim.Adam):
    """:class:`torch.optim.Adam` (defaults: no weight decay, no AMSGrad) whose step runs on flat buffers.

    torch's CPU default steps each parameter in turn, ~9 tensor ops per parameter: 144 ops
    for a 3x64 MLP (8 parameters), every one dispatch-bound at these sizes (2.1 ms of CPU a
    step on the AMD EPYC of issue 12, where an update, making two, takes ~19 ms). Here the
    moments live in two flat tensors and the parameters are gathered into a third, so a step
    is ``_single_tensor_adam``'s elementwise arithmetic once over all of them, then one
    copy back: ~0.35 ms. Elementwise results do not depend on the layout, so parameters and
    moments stay bit-identical to :class:`torch.optim.Adam`'s (tested over hundreds of
    steps), and :meth:`state_dict` / :meth:`load_state_dict` are Adam's: checkpoints go
    either way. The parameters' own tensors are never replaced (a loss holding them, as
    TorchRL's functional parameters do, sees every step).

    The flat path needs every parameter to have a gradient and one shared step count;
    otherwise (or with an option it does not cover) the step is Adam's own.

    Examples:
        >>> net = torch.nn.Linear(3, 2)
        >>> opt = FlatAdam(net.parameters(), lr=1e-3)
        >>> net(torch.ones(4, 3)).sum().backward()
        >>> opt.step()
        >>> int(opt.state[net.weight]["step"])
        1
    """

    def __init__(self, params, lr: float = 1e-3, **kwargs) -> None:
        super().__init__(params, lr=lr, **kwargs)
        self._params = [p for group in self.param_groups for p in group["params"]]
        g = self.param_groups[0]
        self._flat_ok = (len(self.param_groups) == 1 and not g["amsgrad"] and not g["maximize"]
                         and g["weight_decay"] == 0 and not g["capturable"] and not g["differentiable"]
                         and not g["foreach"] and not g["fused"] and not isinstance(g["lr"], torch.Tensor)
                         and all(p.dtype == self._params[0].dtype and not p.is_complex() for p in self._params))
        self._flat = None  # (params, exp_avg, exp_avg_sq, steps, param views), built at the first step
        self.register_load_state_dict_post_hook(FlatAdam._unflatten)

    @staticmethod
    def _unflatten(opt: "FlatAdam") -> None:
        opt._flat = None  # the loaded state is in new tensors: re-flatten at the next step

    def _flatten(self) -> bool:
        """Copy the state into flat buffers and make it views of those; a buffer for the parameters.

        Returns whether the parameters share one step count (else no buffers are kept).
        """
        ps = self._params
        for p in ps:  # Adam's lazy initialization, as its first step would do it
            st = self.state[p]
            if not st:
                st["step"] = torch.tensor(0.0, dtype=torch.float32)
                st["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                st["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        steps = torch.stack([self.state[p]["step"].detach() for p in ps])
        if not bool((steps == steps[0]).all()):
            return False
        sizes = [p.numel() for p in ps]
        flats = [torch.cat([self.state[p][k].detach().reshape(-1) for p in ps]) for k in ("exp_avg", "exp_avg_sq")]
        param = torch.empty_like(flats[0])
        for i, (p, m, v) in enumerate(zip(ps, flats[0].split(sizes), flats[1].split(sizes))):
            self.state[p].update(step=steps[i], exp_avg=m.view_as(p), exp_avg_sq=v.view_as(p))
        views = [v.view_as(p) for v, p in zip(param.split(sizes), ps)]
        self._flat = (param, *flats, steps, views)
        return True

    def share_memory_(self) -> tuple:
        """Move the state (flattened now if it is not yet) into shared memory, in place.

        For :class:`~hacx_torchrl.learner_process.LearnerProcess`: a forked process stepping
        this optimizer then steps the same moments and counts. Returns the flat buffers,
        which stay this optimizer's until a :meth:`load_state_dict` or a step of Adam's own.
        """
        if not self._flat_ok or (self._flat is None and not self._flatten()):
            raise ValueError("FlatAdam.share_memory_: needs the flat path (one group, plain Adam options, "
                             "one step count)")
        for t in self._flat[1:4]:  # the moments and the step counts (the state's views follow)
            t.share_memory_()
        return self._flat

    @torch.no_grad()
    def step(self, closure=None):
        ps = self._params
        grads = [p.grad for p in ps]
        if not self._flat_ok or any(g is None or g.is_sparse for g in grads):
            self._flat = None  # Adam's own step; its state goes back into the buffers next time
            return super().step(closure)
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        if (self._flat is None or self._flat[0].device != ps[0].device) and not self._flatten():
            self._flat = None
            super().step()
            return loss
        param, exp_avg, exp_avg_sq, steps, views = self._flat
        group = self.param_groups[0]
        lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
        grad = torch.cat([g.reshape(-1) for g in grads])
        torch.cat([p.reshape(-1) for p in ps], out=param)
        steps.add_(1)
        step = steps[0].item()
        # _single_tensor_adam's sequence (capturable=False), on all parameters at once
        exp_avg.lerp_(grad, 1 - beta1)
        exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
        bias_correction1 = 1 - beta1**step
        bias_correction2 = 1 - beta2**step
        step_size = lr / bias_correction1
        denom = (exp_avg_sq.sqrt() / bias_correction2**0.5).add_(eps)
        param.addcdiv_(exp_avg, denom, value=-step_size)
        torch._foreach_copy_(ps, views)
        return loss
