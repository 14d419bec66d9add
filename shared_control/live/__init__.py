"""Live sessions: a person or a haptic device drives the master in real time (``shared-control live``).

- :mod:`.wire`: the bridge's versioned UDP wire format (STATE in, COMMAND out, HELLO, BYE);
- :mod:`.link`: the simulator's end of the bridge (:class:`~.link.UdpLink`);
- :mod:`.local`: the keyboard and SpaceMouse-class inputs (rate control, no force rendered);
- :mod:`.session`: :class:`~.session.DeviceOperator`, the operator whose hand comes from a device,
  the pacing, the safe stop;
- :mod:`.trial`: :func:`~.trial.run_live`, ``run``'s trial with that operator;
- :mod:`.adapter`: the reference adapter, a simulated device (``shared-control device-sim``);
- :mod:`.view`: the MuJoCo viewer where a display exists.
"""
