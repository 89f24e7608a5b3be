//! Lines to the host over semihosting: each line is formatted into a
//! buffer and written with one semihosting call.

use apm_core::{Command, StepError};
use apm_replay::record::{write_solve, write_step, Metrics, SolveRecord};
use core::fmt::{self, Write};
use cortex_m_semihosting::hio::{self, HostStream};

/// Longest line, bytes (a command line is about 300).
const LINE_BYTES: usize = 768;

/// Why the host could not be written to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputError {
    /// The debugger (QEMU) offers no stdout.
    NoStdout,
    /// A line did not fit in [`LINE_BYTES`].
    LineTooLong,
    /// The semihosting write failed.
    Write,
}

impl fmt::Display for OutputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OutputError::NoStdout => f.write_str("semihosting offers no stdout"),
            OutputError::LineTooLong => write!(f, "a line is longer than {LINE_BYTES} bytes"),
            OutputError::Write => f.write_str("semihosting write failed"),
        }
    }
}

/// The host's stdout and a line buffer.
pub struct Output {
    stream: HostStream,
    line: LineBuffer,
}

impl Output {
    /// Opens semihosting stdout.
    pub fn open() -> Result<Self, OutputError> {
        Ok(Self {
            stream: hio::hstdout().map_err(|()| OutputError::NoStdout)?,
            line: LineBuffer::new(),
        })
    }

    /// Writes `args` and a newline.
    pub fn line(&mut self, args: fmt::Arguments<'_>) -> Result<(), OutputError> {
        self.line.clear();
        self.line
            .write_fmt(args)
            .and_then(|()| self.line.write_char('\n'))
            .map_err(|fmt::Error| OutputError::LineTooLong)?;
        self.flush()
    }

    /// Writes the `step` record of one controller step.
    pub fn step(
        &mut self,
        controller: &str,
        frame: usize,
        metrics: Metrics,
        outcome: &Result<Command<f32>, StepError<f32>>,
    ) -> Result<(), OutputError> {
        self.line.clear();
        write_step(&mut self.line, controller, frame, metrics, outcome)
            .map_err(|fmt::Error| OutputError::LineTooLong)?;
        self.flush()
    }

    /// Writes a `solve` record.
    #[cfg_attr(not(feature = "qp-dense"), allow(dead_code))]
    pub fn solve(&mut self, record: &SolveRecord<'_>) -> Result<(), OutputError> {
        self.line.clear();
        write_solve(&mut self.line, record).map_err(|fmt::Error| OutputError::LineTooLong)?;
        self.flush()
    }

    fn flush(&mut self) -> Result<(), OutputError> {
        self.stream
            .write_all(self.line.as_bytes())
            .map_err(|()| OutputError::Write)
    }
}

/// A fixed buffer that refuses what does not fit.
struct LineBuffer {
    bytes: [u8; LINE_BYTES],
    len: usize,
}

impl LineBuffer {
    const fn new() -> Self {
        Self {
            bytes: [0; LINE_BYTES],
            len: 0,
        }
    }

    fn clear(&mut self) {
        self.len = 0;
    }

    fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

impl Write for LineBuffer {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let end = self.len + s.len();
        let dst = self.bytes.get_mut(self.len..end).ok_or(fmt::Error)?;
        dst.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}
