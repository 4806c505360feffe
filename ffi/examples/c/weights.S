/* The weight file the example embeds, 16-byte aligned as the format requires.
 * TRAJ_WEIGHTS is its path, given on the compiler's command line
 * (-DTRAJ_WEIGHTS='"models/ncsnv2-ngf8-n64/ncsnv2-ngf8-n64-f16.trajw"'). */
  .section .rodata.traj_weights, "a"
  .balign 16
  .global traj_weights
traj_weights:
  .incbin TRAJ_WEIGHTS
  .global traj_weights_end
traj_weights_end:
#if defined(__linux__)
  .section .note.GNU-stack, "", %progbits
#endif
