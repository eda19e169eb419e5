"""Authenticated frames, SecOC style (issue 25): the building blocks the wire's frames use
(hil.protocol.secure, hil.host.secure, firmware_sim.security, hil.record.reverify).

- `keys`: key files (one AES-128 key per node and direction, mode 0600), the `Key` that hides its bytes
- `mac`: AES-128-CMAC over data id + payload + the 64-bit freshness value, truncated, checked in constant time
- `freshness`: 64-bit epoch | counter values, the sender that never reuses one, the receiver that
  rebuilds them from their low bits and refuses replays and jumps
- `files`: atomic writes and the ssh-like mode check
- `slots`: a receiver's last accepted value in two slots of a file, written in place (the drive's)
- `pairing`: authenticators paired with the frames they authenticate, a verdict on each frame
  (the drive runs it, and the audit again offline)

A foundation room (docs/architecture.md): the drive emulator and the host both import it, and it
imports nothing of ours but itself.
"""
