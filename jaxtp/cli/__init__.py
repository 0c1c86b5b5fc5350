"""The command-line layer shared by ``scripts/``: ``common`` (exit status 2 with one line for
bad input, ``--debug``, log lines on stderr) and ``eval`` (the evaluation scripts' flags,
evaluation, tables, JSON and files).

Nothing is imported here: import the module you need.
"""
