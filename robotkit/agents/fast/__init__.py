"""The TD3 family's fast path (``--fast-path on``, the default), beside the plain autograd
TD3 it is checked against (:mod:`robotkit.agents.td3`).

- :mod:`~robotkit.agents.fast.td3`: :class:`~robotkit.agents.fast.td3.TD3`, the update put
  together from the kernels below;
- :mod:`~robotkit.agents.fast.gradients`: hand-written forward and backward passes of the
  ReLU MLPs and the stacked twin critic, optionally with bfloat16 products;
- :mod:`~robotkit.agents.fast.adam`: Adam as a function of tensors (fused or ``_foreach``);
- :mod:`~robotkit.agents.fast.compiled`: one update compiled by ``torch.compile``;
- :mod:`~robotkit.agents.fast.numpy_actor`: the actor's forward pass in numpy, for acting;
- :mod:`~robotkit.agents.fast.layout`: the stacked critic's layout beside ``nn.Linear``'s;
- :mod:`~robotkit.agents.fast.foreach`: Polyak averaging and hard copies in one fused call
  (every agent's; torch's private ``_foreach`` kernels stay in this package).

None of them defines what an update does: :mod:`robotkit.agents.td3` does, in plain
autograd, and ``tests/test_reference.py`` runs whole updates of both from the same state on
the same batches, so a torch upgrade that changes one of the private APIs used here
(``_fused_adam_``, ``aten.threshold_backward``, ``skip_guard_eval_unsafe``, ...) fails those
tests first.
"""
