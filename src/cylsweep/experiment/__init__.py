"""The experimental side: measured data, validation against it, identification, synthetic truth.

One module per concept: `data` (the measured-data format, loader and writer), `velocity` (the
documented differentiation filter), `measured` (driving the models with measured u(t) from the
measured initial state), `validate`, `identify`, `truth` (the richer synthetic truth), `synth`
(realistic synthetic experiments) and `figures`.
"""
