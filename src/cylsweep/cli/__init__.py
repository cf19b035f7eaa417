"""The `cylsweep` command: `main.main` parses the arguments, runs the command and turns every
`CylsweepError` into one line and its exit code.

`parser` holds the arguments, `commands` the commands (library calls), `format` how they
print, `progress` the sweep's progress bar.
"""
