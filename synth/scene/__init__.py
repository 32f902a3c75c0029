"""Scenes: the plain-data spec and its YAML round trip (:mod:`~synth.scene.spec`), the registries
it is validated against (meshes, textures, lights), and the seeded procedural sampler
(:mod:`~synth.scene.sampler`) with its layouts, object families and materials."""
