//! Stack use, by painting: the free stack below the caller is filled with
//! a pattern before a piece of work (a step, a step and its output line,
//! building the controllers), and the lowest word that no longer holds it
//! afterwards marks how deep the work went. Added to the depth of the
//! caller's own frame below the top of the stack ([`depth_of`]), that is
//! the stack the whole program needed at that point.
//!
//! The painting function's own frame and guard (a few dozen bytes) are
//! not painted, so a depth is never reported below them.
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
    /// The initial stack pointer (top of RAM), from `link.x`.
    static _stack_start: u32;
}

/// Bytes of stack in use at `sp`: from the initial stack pointer down.
pub fn depth_of(sp: u32) -> u32 {
    // Taking the address of a linker symbol reads nothing.
    let top = core::ptr::addr_of!(_stack_start) as usize;
    top.saturating_sub(sp as usize) as u32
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
    /// since [`paint`] (may be read more than once: after a step, then
    /// after its output).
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
