"""Services the flight stack shares with the MAVLink side: the stored plans and their
checks, and the queues between the wire and the flight stack (``vehicle_link``). They hold
no vehicle internals: the MAVLink side imports these, the records (``common``) and the
parameters (``autopilot.params``) only."""
