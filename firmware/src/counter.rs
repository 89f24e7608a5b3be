//! Instructions per step, counted by QEMU.
//!
//! QEMU emulates no cycle counter (the DWT's `CYCCNT` reads zero) and
//! Debian's QEMU 7.2 ships no TCG plugins, so the count comes from QEMU's
//! deterministic instruction counting instead: under `-icount shift=8` the
//! virtual clock advances exactly 2^8 ns per executed guest instruction,
//! and the SysTick timer, clocked from the board's 25 MHz system clock,
//! runs on that virtual clock. One instruction is therefore 6.4 SysTick
//! ticks, and a tick count converts back to instructions exactly after
//! rounding. QEMU makes device reads instruction-exact under `-icount`
//! (it ends the translation block at the I/O access), so the two reads of
//! the counter bracket exactly the instructions between them; the cost of
//! the two reads themselves is measured once and subtracted.
//!
//! The firmware checks the counter on a block of exactly 1,000 `nop`s
//! ([`nop_block`]) and prints the result; `scripts/firmware-check` fails
//! unless it reads 1,000.
//!
//! The count is of *instructions*, not cycles: QEMU models no pipeline,
//! flash wait states or FPU latencies.

use core::sync::atomic::{compiler_fence, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;

/// QEMU's `-icount shift`: 2^`ICOUNT_SHIFT` ns of virtual time per
/// instruction. Must match the runner's command line (`.cargo/config.toml`,
/// `scripts/firmware-check`).
pub const ICOUNT_SHIFT: u32 = 8;

/// The SysTick's processor clock on QEMU's `mps2-an386`, Hz (the MPS2
/// FPGA's 25 MHz SYSCLK).
pub const SYSCLK_HZ: u64 = 25_000_000;

/// `nop`s in [`nop_block`].
pub const NOP_BLOCK_LEN: u32 = 1000;

/// The SysTick counts down through 24 bits.
const RELOAD: u32 = 0x00FF_FFFF;

/// SysTick ticks to instructions, rounded to the nearest.
fn ticks_to_instructions(ticks: u32) -> u32 {
    let per_instruction_den = SYSCLK_HZ << ICOUNT_SHIFT; // ticks · 1e9 per instruction
    let scaled = u64::from(ticks) * 1_000_000_000;
    ((scaled + per_instruction_den / 2) / per_instruction_den) as u32
}

/// Counts the instructions a closure executes; owns the SysTick.
pub struct InstructionCounter {
    _syst: SYST,
    overhead: u32,
}

impl InstructionCounter {
    /// Runs the SysTick free from the processor clock (no interrupt) and
    /// measures the cost of reading it twice (one instruction: the second
    /// read).
    pub fn start(mut syst: SYST) -> Self {
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_counter();
        let mut counter = Self {
            _syst: syst,
            overhead: 0,
        };
        // The first interval after enabling the timer reads one
        // instruction long (observed: the timer has only just started); the
        // smallest of a few is the cost of the reads.
        counter.overhead = (0..4)
            .map(|_| ticks_to_instructions(counter.ticks(|| ()).0))
            .min()
            .unwrap_or(0);
        counter
    }

    /// Instructions `f` executes (`f` is inlined here; a call it makes
    /// counts with its prologue, epilogue and argument moves), and its
    /// result. Intervals must stay under 2^24 ticks (2.6 M instructions).
    #[inline(always)]
    pub fn count<R>(&self, f: impl FnOnce() -> R) -> (u32, R) {
        let (ticks, r) = self.ticks(f);
        (
            ticks_to_instructions(ticks).saturating_sub(self.overhead),
            r,
        )
    }

    #[inline(always)]
    fn ticks<R>(&self, f: impl FnOnce() -> R) -> (u32, R) {
        // The fences keep the memory accesses of `f` (its inputs are read
        // from and its result written to memory) between the two reads.
        compiler_fence(Ordering::SeqCst);
        let t0 = SYST::get_current();
        compiler_fence(Ordering::SeqCst);
        let r = f();
        compiler_fence(Ordering::SeqCst);
        let t1 = SYST::get_current();
        compiler_fence(Ordering::SeqCst);
        (t0.wrapping_sub(t1) & RELOAD, r)
    }
}

/// Ten copies of a string literal.
macro_rules! ten {
    ($s:expr) => {
        concat!($s, $s, $s, $s, $s, $s, $s, $s, $s, $s)
    };
}

/// Exactly [`NOP_BLOCK_LEN`] `nop` instructions, inline. Spelt out rather
/// than `.rept`: the compiler sizes inline assembly by its statements, and
/// must know the block is 2 kB to keep its literal loads in range.
#[inline(always)]
pub fn nop_block() {
    // SAFETY: `nop` has no effect on memory, registers or flags.
    #[allow(unsafe_code)]
    unsafe {
        core::arch::asm!(
            ten!(ten!(ten!("nop\n"))),
            options(nomem, nostack, preserves_flags)
        );
    }
}
