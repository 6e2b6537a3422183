"""The controllers: LQG synthesis, the shipped design route, discretisation, export.

LQG gains and designs, the shipped design (Padé design model, discrete design, balanced
truncation), the plain unreduced LQG, the zero-order-hold controller and its
sampled-data loop, the export of the controller the generated C holds, modal skyhook,
the weight tuner, the ``flexrail-controller/1`` file, the LQG/LTR design with the
actuator in the model, the disk margins at the actuator inputs and the family of
LQG/LTR designs scheduled on speed and payload.  It may import
``plant`` (and what ``plant`` may import); never ``report`` or ``sweep``.
"""
