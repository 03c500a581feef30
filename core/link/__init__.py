"""The HIL link's bytes: MAVLink 2 framing and the messages of PX4's simulator interface, in
memory, without sockets (the transports live with the gateway and the autopilot)."""
