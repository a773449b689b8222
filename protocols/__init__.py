"""Pure codecs of the bench devices' command languages: no I/O, standard library only.

Each codec serves both sides of the wire: drivers (`rig/`) encode requests and parse
replies; emulators (`firmware_emulator/`) parse requests and encode replies.
"""
