/* blob.S: the model blob as read-only data in flash (MODEL_BLOB is its path), so the
 * program opens it in place: the C API borrows it, nothing copies it to RAM. */
  .section .rodata.model_blob, "a"
  .balign 16
  .global model_blob
model_blob:
  .incbin MODEL_BLOB
  .global model_blob_end
model_blob_end:
  .section .note.GNU-stack,"",%progbits
