//! The sensor's 24-bit millisecond clock: unwrapping and host-time correction (scip2.md §5.3,
//! §8).
//!
//! Every scan carries the clock at its first step; it wraps every 2^24 ms (4.66 h). `TM1`
//! returns the same clock on demand, so a host can pair its own clock with the sensor's: the
//! sample with the shortest round trip bounds the offset best (the reply was produced somewhere
//! inside the round trip, so its midpoint is off by at most half of it).

/// Removes the wrap-around of the 24-bit clock by counting wraps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SensorClock {
    last: Option<u32>,
    wraps: u64,
}

const WRAP: u64 = 1 << 24;

impl SensorClock {
    /// A clock that has seen nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The unwrapped time of a raw 24-bit reading, ms. A reading more than half a period
    /// (2^23 ms, 2.3 h) below the previous one is a wrap; smaller steps back are taken as
    /// they are (a sensor never steps back, but a reset — `RS` — does, see [`Self::reset`]).
    pub fn unwrap(&mut self, raw_ms: u32) -> u64 {
        let raw = raw_ms & 0xFF_FFFF;
        if let Some(last) = self.last
            && raw < last
            && last - raw > (1 << 23)
        {
            self.wraps += 1;
        }
        self.last = Some(raw);
        self.wraps * WRAP + u64::from(raw)
    }

    /// Forgets the history (after `RS`, which sets the sensor clock to zero).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// One `TM1` exchange: host time just before sending, host time on receiving the reply, and the
/// sensor time in the reply (already unwrapped), all in seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TmSample {
    /// Host time when `TM1` was sent, s.
    pub host_sent_s: f64,
    /// Host time when the reply arrived, s.
    pub host_received_s: f64,
    /// Sensor time in the reply, s.
    pub sensor_s: f64,
}

/// Host time = sensor time + `offset_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClockSync {
    /// Host minus sensor time, s.
    pub offset_s: f64,
    /// Uncertainty of `offset_s`: half the best round trip, s.
    pub uncertainty_s: f64,
}

impl ClockSync {
    /// The offset from the sample with the shortest round trip; `None` without samples.
    pub fn from_samples(samples: &[TmSample]) -> Option<Self> {
        samples
            .iter()
            .filter(|s| s.host_received_s >= s.host_sent_s)
            .min_by(|a, b| {
                let ra = a.host_received_s - a.host_sent_s;
                let rb = b.host_received_s - b.host_sent_s;
                ra.total_cmp(&rb)
            })
            .map(|s| ClockSync {
                offset_s: 0.5 * (s.host_sent_s + s.host_received_s) - s.sensor_s,
                uncertainty_s: 0.5 * (s.host_received_s - s.host_sent_s),
            })
    }

    /// The host time of sensor time `sensor_s`.
    pub fn host_time_s(&self, sensor_s: f64) -> f64 {
        sensor_s + self.offset_s
    }

    /// Keeps the estimate causal as the two clocks drift apart: a scan whose first step was
    /// measured at `sensor_s` and whose last step followed `sweep_s` later cannot have arrived
    /// before then. If the estimate says it did, the offset is lowered to match.
    pub fn observe_arrival(&mut self, sensor_s: f64, sweep_s: f64, arrived_host_s: f64) {
        let earliest = self.host_time_s(sensor_s) + sweep_s;
        if arrived_host_s < earliest {
            self.offset_s -= earliest - arrived_host_s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwraps_the_24_bit_clock() {
        let mut c = SensorClock::new();
        assert_eq!(c.unwrap(0xFF_FFF0), 0xFF_FFF0);
        assert_eq!(c.unwrap(0x00_0009), WRAP + 9);
        assert_eq!(c.unwrap(0x00_0022), WRAP + 0x22);
        // A small step back (not a wrap) is taken as it is.
        assert_eq!(c.unwrap(0x00_0020), WRAP + 0x20);
        c.reset();
        assert_eq!(c.unwrap(5), 5);
    }

    #[test]
    fn offset_from_the_tightest_round_trip() {
        let samples = [
            TmSample {
                host_sent_s: 100.0,
                host_received_s: 100.010,
                sensor_s: 4.0,
            },
            TmSample {
                host_sent_s: 100.1,
                host_received_s: 100.102,
                sensor_s: 4.1005,
            },
        ];
        let s = ClockSync::from_samples(&samples).unwrap();
        assert!((s.offset_s - 96.0005).abs() < 1e-9);
        assert!((s.uncertainty_s - 0.001).abs() < 1e-9);
        assert!(ClockSync::from_samples(&[]).is_none());
        let mut s = s;
        s.observe_arrival(5.0, 0.02, 101.0);
        assert!((s.host_time_s(5.0) + 0.02 - 101.0).abs() < 1e-9);
    }
}
