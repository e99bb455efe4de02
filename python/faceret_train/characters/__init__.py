"""Faces to train and test on: the procedural demo pair (`demo`), characters of the ICT-FaceKit
model (`ict`, from the packed model of `ict_import`, shaped by `stylise`, `expression_style`,
`floating_pieces` and `remesh`), avatars around a face (`avatar`), and landmarks placed on any
face (`landmarks_auto`, measured by `landmarks_eval`)."""
