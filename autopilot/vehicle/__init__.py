"""One SITL vehicle process, read top down from ``pida-sitl`` to the motor command:

- ``cli.py``: the ``pida-sitl`` options, one ready line, signals, one-line errors;
- ``process.py``: ``SitlProcess``, the composition root: the vehicle, its MAVLink endpoint
  (``autopilot.mavlink``, given only the ``autopilot.services.vehicle_link`` services) and
  the scheduler; it blocks on the sockets while it waits;
- ``scheduler.py``: the lockstep scheduler: simulated time drives navigation (50 Hz), the
  compiled closed loop (physics 500 Hz, control 250 Hz) and MAVLink (50 Hz); the wall clock
  only paces it;
- ``vehicle.py``: ``Vehicle`` wires commander, failsafes, land detector, home, the flight
  tasks and the flight core together and runs one navigation step;
- ``actions.py``: what commands ask of the vehicle (arm, modes, takeoff, goto, ...);
  ``command_handler.py`` turns each ``vehicle_command`` into one of them;
- ``topics.py``: the records the vehicle publishes for the MAVLink side;
- ``core.py``: ``FlightCore``: the world and the flight stack's inner loops of one vehicle,
  flown by the compiled closed-loop step (``autopilot.closed_loop``);
- ``battery.py``: the pack that drains with thrust; ``vision_task.py``: the camera and
  perception of ``--world``; ``camera_capture.py``: its photos (files, geotags);
  ``swarm.py``: ``pida-swarm``.
"""
