"""The `cylsweep` command: `main.main` parses the arguments, runs the command and turns every
`CylsweepError` into one line and its exit code.

`parser` holds the arguments (importing no JAX), `commands` the commands (cheap checks, then
the library calls), `format` how they print, `progress` the displays of progress (the
terminal bar, the spinner, the log: `cylsweep.progress.ProgressMeter`s).
"""
