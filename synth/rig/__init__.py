"""The hardware as data: the stereo rig's geometry, the projected pattern and the spectra of the
projector primaries and the camera QE. Nothing here renders or imports a later stage."""
