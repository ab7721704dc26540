"""Poppy Humanoid upper-body hardware path: the velocity-level controller on the real robot
through pypot (paper Sec. VI-D, 50 Hz), or on pypot's dummy IO.

One module per job, imported from the submodule (this package imports nothing, so
``vfi_drake.robot.scenario`` can load :mod:`.config` without the LeafSystem or pypot):

- :mod:`.motors`: the Dynamixel motor table and the pypot configuration built from it;
- :mod:`.config`: :class:`~.config.HardwareConfig` and :class:`~.config.HardwareStatus`;
- :mod:`.safety`: the safety logic as plain NumPy functions (no pypot, no Drake);
- :mod:`.link`: opening the robot through pypot and watching its bus;
- :mod:`.interface`: :class:`~.interface.PoppyHardwareInterface`, the Drake ``LeafSystem``;
- :mod:`.startup`: the station's backend, :func:`~.startup.make_hardware_backend`, with its
  rate check and the collision check of the start-up move.

pypot is an optional dependency (``pip install 'vfi-drake[poppy]'``, see docs/hardware.md),
imported only when a robot is opened (:func:`~.link.connect_poppy`).
"""
