"""Bridges from outside the built-in finite-element model.

* :mod:`pem.bridges.modal_file` -- a bridge from a modal file: natural frequencies, damping
  ratios and mass-normalised mode shapes at stations along the track (netCDF), written from the
  built-in bridge by :func:`pem.bridges.modal_file.write_modal_file` and read as a
  :class:`pem.bridge.ModalBridge` by :func:`pem.bridges.modal_file.read_modal_file`;
* :mod:`pem.bridges.opensees` -- the modal file of a user's OpenSeesPy model, along the deck
  nodes the user names (the optional extra ``pemvbi[opensees]``).
"""
