//! The `--servos PATH[:BAUD]` argument of `apm fly` and `apm vehicle`.

/// A serial device and its baud rate.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServoPort {
    /// Device path (or, for `apm vehicle`, where the emulated bus's
    /// pseudo-terminal is linked).
    pub path: String,
    /// Baud rate.
    pub baud: u32,
}

impl ServoPort {
    /// The XH430's factory baud rate (ROBOTIS e-Manual, XH430-W350, Baud
    /// Rate (8): 1 = 57600 bps).
    pub const DEFAULT_BAUD: u32 = 57_600;

    /// `PATH` or `PATH:BAUD`; a suffix after the last ':' that is not a
    /// number is part of the path.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (path, baud) = match s.rsplit_once(':') {
            Some((p, b)) if !b.is_empty() && b.bytes().all(|c| c.is_ascii_digit()) => {
                let baud: u32 = b
                    .parse()
                    .ok()
                    .filter(|b| *b > 0)
                    .ok_or_else(|| format!("baud rate '{b}' is not a positive integer"))?;
                (p, baud)
            }
            _ => (s, Self::DEFAULT_BAUD),
        };
        if path.is_empty() {
            return Err(format!("'{s}' names no device"));
        }
        Ok(Self {
            path: path.to_string(),
            baud,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_and_optional_baud() {
        assert_eq!(
            ServoPort::parse("/dev/ttyUSB0:1000000"),
            Ok(ServoPort {
                path: "/dev/ttyUSB0".into(),
                baud: 1_000_000
            })
        );
        assert_eq!(ServoPort::parse("/dev/ttyUSB0").unwrap().baud, 57_600);
        assert_eq!(
            ServoPort::parse("/dev/ttyUSB0:0"),
            Err("baud rate '0' is not a positive integer".into())
        );
        assert_eq!(
            ServoPort::parse(":57600"),
            Err("':57600' names no device".into())
        );
    }
}
