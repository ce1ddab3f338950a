"""usv-berthing visualization: meshcat playback, offline HTML and matplotlib figures.

Reads trajectory CSV + JSON sidecars and run directories; imports neither torch nor ``rlfd``."""
