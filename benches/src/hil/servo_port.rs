//! The `--servos PATH[:BAUD]` argument of `apm fly` and `apm vehicle`.

/// A serial device and its baud rate.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServoPort {
    /// Device path (or, for `apm vehicle`, where the emulated bus's
    /// pseudo-terminal is linked).
    pub path: String,
    /// Baud rate, when given (otherwise the servo configuration's).
    pub baud: Option<u32>,
}

impl ServoPort {
    /// Reads a servo-bus configuration from TOML, or the default (the
    /// paper's arm); validated.
    pub fn load_config(
        path: Option<&std::path::Path>,
    ) -> Result<apm_adapters::dynamixel::ServoBusConfig, String> {
        let config: apm_adapters::dynamixel::ServoBusConfig = match path {
            None => Default::default(),
            Some(p) => {
                let text =
                    std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
                let name = p.display().to_string();
                apm_sim::config_text::parse(&text, Some(&name), &Default::default())
                    .map_err(|e| e.to_string())?
            }
        };
        config
            .validate()
            .map_err(|e| format!("servo configuration: {e}"))?;
        Ok(config)
    }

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
                (p, Some(baud))
            }
            _ => (s, None),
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
                baud: Some(1_000_000)
            })
        );
        assert_eq!(ServoPort::parse("/dev/ttyUSB0").unwrap().baud, None);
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
