"""Log replay, paced playback, live streaming and the ``gbe`` command-line glue."""
