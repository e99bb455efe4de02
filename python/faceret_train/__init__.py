"""faceret trainer: meshes, landmarks, pooling tables and (later) the GCN retargeting model."""
