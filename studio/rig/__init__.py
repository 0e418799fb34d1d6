"""Rig control: the wire protocol, the serial client, the emulators, port discovery, rig config.

No Qt here (``tests/test_architecture.py``). Importing this package registers the ``sim://``
URL scheme with pyserial (:func:`studio.rig.sim.register`).

- :mod:`studio.rig.protocol` encode/decode, pure (``docs/rig-protocol.md`` is the spec)
- :mod:`studio.rig.client` :class:`~studio.rig.client.RigClient`: one thread owns the port
- :mod:`studio.rig.sim` ``sim://`` in-process emulator with injectable faults
- :mod:`studio.rig.emulator` the real firmware built and run in simavr (pty + pin log)
- :mod:`studio.rig.config` TOML rig configuration; :mod:`studio.rig.discovery` ports
- :mod:`studio.rig.riglog` the session's rig log (JSON lines)
"""

from studio.rig.sim import register as _register_sim

_register_sim()
