"""Table 1's learned baselines that are not selector ablations: closed-loop policies trained by
imitation of the library (:mod:`vbes.baselines.imitation`)."""
