"""3D perception for the selector: batched camera and voxel-grid math in PyTorch
(:mod:`~vbes.perception.geometry`), the GRNN feature network (:mod:`~vbes.perception.grnn`),
its self-supervised heads (:mod:`~vbes.perception.heads`) and the 3D detector
(:mod:`~vbes.perception.detector`)."""
