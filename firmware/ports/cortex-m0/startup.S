/* startup.S — Cortex-M0 (ARMv6-M) reset for QEMU's microbit (nRF51822): .data copied, .bss zeroed,
 * the stack painted (for the high-water mark), then main(); its return value goes to exit().
 * Thumb-1 only: no post-indexed loads/stores, no IT blocks, low registers for arithmetic. */
    .syntax unified
    .cpu cortex-m0
    .thumb

    .section .isr_vector, "a", %progbits
    .align 2
    .global g_vectors
g_vectors:
    .word _estack
    .word Reset_Handler
    .word Fault_Handler      /* NMI */
    .word Fault_Handler      /* HardFault */
    .word 0, 0, 0, 0, 0, 0, 0
    .word Fault_Handler      /* SVCall */
    .word 0, 0
    .word Fault_Handler      /* PendSV */
    .word Fault_Handler      /* SysTick (polled, never enabled as an interrupt) */

    .text
    .thumb_func
    .global Reset_Handler
    .type Reset_Handler, %function
Reset_Handler:
    ldr r0, =_sdata
    ldr r1, =_edata
    ldr r2, =_sidata
1:  cmp r0, r1
    bhs 2f
    ldr r3, [r2]
    str r3, [r0]
    adds r0, r0, #4
    adds r2, r2, #4
    b 1b
2:  ldr r0, =_sbss
    ldr r1, =_ebss
    movs r3, #0
3:  cmp r0, r1
    bhs 4f
    str r3, [r0]
    adds r0, r0, #4
    b 3b
4:  ldr r0, =_estack
    ldr r1, =_stack_size
    subs r0, r0, r1
    mov r1, sp
    subs r1, r1, #64
    ldr r3, =0x5A5A5A5A
5:  cmp r0, r1
    bhs 6f
    str r3, [r0]
    adds r0, r0, #4
    b 5b
6:  bl main
    bl exit
7:  b 7b
    .size Reset_Handler, . - Reset_Handler

    .thumb_func
    .weak Fault_Handler
    .type Fault_Handler, %function
Fault_Handler:
    ldr r0, =hf_m0_fault
    bx r0
    .size Fault_Handler, . - Fault_Handler

    .thumb_func
    .weak _init
    .type _init, %function
_init:
    bx lr
    .size _init, . - _init
    .thumb_func
    .weak _fini
    .type _fini, %function
_fini:
    bx lr
    .size _fini, . - _fini
