"""The mirror of the Rust crate `crates/faceret`: meshes and animations (`mesh`), the file
formats (`obj`, `objseq`, `gltf`, `gltf_write`, `livelink`), parts of a file (`region`), target
names (`names`), the 88 landmarks (`landmarks`) and the pooling tables (`tables`, bit-identical
to Rust's: `vectors`), units, and the small pieces every layer uses (`errors`, `atomic`,
`jsonfile`, `paths`). Nothing here imports the trainer.
"""
