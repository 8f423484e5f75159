"""The lowest layer: grid geometry and conventions, the sonar model, the beam cone, atomic writes.

Nothing here knows a fusion rule, a file format above the byte level, or a reader.
"""
