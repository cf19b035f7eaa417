"""The Python API's faces, beside the command line's (`cylsweep.cli`), at the top of the layers:

- `api`: `cylsweep.sweep`, a sweep from Python with the display of progress chosen for where
  it runs (`cylsweep.run.arguments` does the work);
- `notebook`: that display in a Jupyter kernel, one line of the cell's output updated in
  place (`NotebookLine`); in a terminal it is the command's bar (`cylsweep.cli.progress`).
"""
