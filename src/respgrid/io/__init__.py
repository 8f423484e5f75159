"""Readers and writers: readings files, rigs, state files (later: logs, bags, map_server).

Every reader raises a :class:`respgrid.errors.RespgridError` subclass naming the file and
the place in it; every writer is atomic (temporary file, then rename) and refuses to
overwrite an existing file unless told to.
"""
