"""The task kinds of the controllers: one module per kind (the protocol in
:mod:`~vfi_drake.control.tasks.base`, the single kinds in
:mod:`~vfi_drake.control.tasks.registry`, the stacks in ``multi`` and ``priorities``)."""
