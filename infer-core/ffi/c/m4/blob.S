/* blob.S: the model blob as read-only data (MODEL_BLOB is its path), so the program opens
 * it in place: the C API borrows it, nothing copies it to RAM. It goes to the code memory
 * ("flash") with the other constants, or, when MODEL_SECTION names another section that
 * the link places (the paper-width blob, larger than the 4 MiB code memory), there. */
#ifndef MODEL_SECTION
#define MODEL_SECTION .rodata.model_blob
#endif
  .section MODEL_SECTION, "a"
  .balign 16
  .global model_blob
model_blob:
  .incbin MODEL_BLOB
  .global model_blob_end
model_blob_end:
  .section .note.GNU-stack,"",%progbits
