"""The project's own scenes, in the CS184 COLLADA dialect, and the generator that writes
them (`python -m scenes.make_scenes`; `scenes.make_scenes.bundled_scenes()` lists them)."""
