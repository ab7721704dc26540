"""Poppy Humanoid upper-body hardware path: the velocity-level controller on the real robot
through pypot (paper Sec. VI-D, 50 Hz), or on pypot's dummy IO.

One module per job, imported from the submodule (this package imports nothing, so
``vfi_drake.robot.scenario`` can load :mod:`.config` without the LeafSystem or pypot):

- :mod:`.motors`: the Dynamixel motor table and the pypot configuration built from it;
- :mod:`.config`: :class:`~.config.HardwareConfig` and :class:`~.config.HardwareStatus`;
- :mod:`.safety`: the safety logic as plain NumPy functions (no pypot, no Drake);
- :mod:`.link`: opening a pypot ``Robot`` in this process (dry run) and watching its bus;
- :mod:`.bus`: what the interface needs from a bus, and that bus on a pypot ``Robot``;
- :mod:`.exchange`, :mod:`.driver`, :mod:`.process_bus`: the serial bus in its own process,
  its sync loop on pypot's ``DxlIO``, and the control process's side of it;
- :mod:`.interface`: :class:`~.interface.PoppyHardwareInterface`, the Drake ``LeafSystem``;
- :mod:`.updates`: the interface's log of its updates (stale steps, control-phase timing);
- :mod:`.path`, :mod:`.moves`: the SceneGraph-checked start-up path and the paced move along it;
- :mod:`.startup`: the station's backend, :func:`~.startup.make_hardware_backend`.

pypot is an optional dependency (``pip install 'vfi-drake[poppy]'``, see docs/hardware.md),
imported only when a robot is opened: in the driver process, or by :func:`~.link.connect_poppy`.
"""
