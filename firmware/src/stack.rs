//! Stack used by a step, by painting: the free stack below the caller is
//! filled with a pattern before the step, and the lowest word that no
//! longer holds it afterwards marks how deep the step went.
//!
//! Words the step reserves but never writes are not seen (they need no
//! memory to be correct either), and a written word that happens to equal
//! the pattern would hide the words above it; the pattern is chosen to be
//! an unlikely float (a NaN with a payload) and address.
#![allow(unsafe_code)]

/// The paint.
const PAINT: u32 = 0x7FA5_5A5A;

/// Bytes of stack painted below the caller, at most (a step needs far less).
const WINDOW_BYTES: usize = 16 * 1024;

/// Bytes left unpainted just below [`paint`]'s own stack pointer.
const GUARD_BYTES: usize = 16;

extern "C" {
    /// End of the statics (`.bss`, `.uninit`), from cortex-m-rt's `link.x`:
    /// the stack may grow down to here.
    static __sheap: u32;
}

/// A painted stack window, to be read back after the step.
pub struct Painted {
    /// The caller's stack pointer: depth is measured from here.
    top: usize,
    /// Lowest painted address.
    bottom: usize,
}

/// Paints the window below `caller_sp` (the stack pointer the step will be
/// called with), down to [`WINDOW_BYTES`] or the end of the statics.
#[inline(never)]
pub fn paint(caller_sp: u32) -> Painted {
    let top = caller_sp as usize;
    // Taking the address of a linker symbol reads nothing.
    let statics_end = core::ptr::addr_of!(__sheap) as usize;
    let bottom = top.saturating_sub(WINDOW_BYTES).max(statics_end) & !3;
    let own_sp = cortex_m::register::msp::read() as usize;
    let end = own_sp.saturating_sub(GUARD_BYTES) & !3;
    let mut p = bottom;
    while p < end {
        // SAFETY: [bottom, end) is RAM between the statics and this
        // function's stack pointer: no static, no live frame (no interrupt
        // is enabled, so nothing else runs on this stack), word-aligned.
        unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
    Painted { top, bottom }
}

impl Painted {
    /// Bytes of stack below the caller's stack pointer that were written
    /// since [`paint`].
    pub fn used_bytes(&self) -> u32 {
        let mut p = self.bottom;
        // SAFETY: the same window `paint` wrote, below the caller's live
        // frames; reading it has no effect.
        while p < self.top && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
            p += 4;
        }
        (self.top - p) as u32
    }
}
