"""Pictures people would rather see than read: landmarks on a face (`figures`), the training
loss curve and the evaluation's frames (`plots`). matplotlib is imported where a picture is
drawn, so the commands that draw none do not pay for it."""
