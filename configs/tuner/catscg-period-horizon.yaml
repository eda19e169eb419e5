# The old name of the default tuner (catscg.yaml, which it now is): kept so that old commands and records load.
extends: catscg
