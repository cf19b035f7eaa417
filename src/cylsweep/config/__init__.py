"""The YAML files a person writes, read strictly.

- `loading`: the strict reader (unique keys, strict finite numbers, YAML 1.2 floats) and the
  one-line error messages that name the file and the key path.
- `blocks`: blocks shared by the files: dimensional θ and the test inputs.
- `job`: the sweep job of `cylsweep run`.
- `info`: the file of `cylsweep info`.

The synthetic experiment's file belongs to the experimental side (`cylsweep.experiment.config`).
"""
