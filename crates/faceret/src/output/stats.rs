//! Error statistics over every vertex of every frame in bounded memory: mean, RMS, the worst
//! (with where it is) and percentiles from a log-spaced histogram (2.3 % resolution).

/// Histogram bins per decade; decades covered from [`LOWEST`] up.
const BINS_PER_DECADE: usize = 100;
const DECADES: usize = 16;
/// The smallest distance the histogram resolves (smaller ones fall in bin 0).
const LOWEST: f64 = 1e-10;

/// Distances (in a mesh's units) seen over a take.
#[derive(Debug, Clone)]
pub struct ErrorStats {
    count: u64,
    sum: f64,
    sum_sq: f64,
    worst: f32,
    worst_at: (usize, usize),
    bins: Vec<u64>,
}

impl Default for ErrorStats {
    fn default() -> Self {
        ErrorStats {
            count: 0,
            sum: 0.0,
            sum_sq: 0.0,
            worst: 0.0,
            worst_at: (0, 0),
            bins: vec![0; BINS_PER_DECADE * DECADES + 1],
        }
    }
}

impl ErrorStats {
    /// Records the distance `e` of `vertex` in `frame`.
    pub fn add(&mut self, frame: usize, vertex: usize, e: f32) {
        let x = f64::from(e);
        self.count += 1;
        self.sum += x;
        self.sum_sq += x * x;
        if e > self.worst || self.count == 1 {
            self.worst = e;
            self.worst_at = (frame, vertex);
        }
        let bin = if x <= LOWEST {
            0
        } else {
            ((x / LOWEST).log10() * BINS_PER_DECADE as f64).ceil() as usize
        };
        let last = self.bins.len() - 1;
        self.bins[bin.min(last)] += 1;
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum / self.count as f64
        }
    }

    pub fn rms(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            (self.sum_sq / self.count as f64).sqrt()
        }
    }

    /// The largest distance and its (frame, vertex).
    pub fn worst(&self) -> (f32, usize, usize) {
        (self.worst, self.worst_at.0, self.worst_at.1)
    }

    /// An upper bound (within 2.3 %) of the `q` quantile, never above the worst.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = (q.clamp(0.0, 1.0) * self.count as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let edge = LOWEST * 10f64.powf(i as f64 / BINS_PER_DECADE as f64);
                return edge.min(f64::from(self.worst));
            }
        }
        f64::from(self.worst)
    }
}

/// Angles (degrees) between two normal fields over a take, in 0.05° bins.
#[derive(Debug, Clone)]
pub struct AngleStats {
    count: u64,
    worst: f32,
    bins: Vec<u64>,
}

const ANGLE_BIN: f32 = 0.05;

impl Default for AngleStats {
    fn default() -> Self {
        AngleStats {
            count: 0,
            worst: 0.0,
            bins: vec![0; (180.0 / ANGLE_BIN) as usize + 1],
        }
    }
}

impl AngleStats {
    /// Records the angle between `a` and `b` (any lengths; a zero vector counts as 90°).
    pub fn add(&mut self, a: [f32; 3], b: [f32; 3]) {
        let dot = f64::from(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]);
        let la = f64::from(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let lb = f64::from(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
        let deg = if la > 0.0 && lb > 0.0 {
            (dot / (la * lb)).clamp(-1.0, 1.0).acos().to_degrees() as f32
        } else {
            90.0
        };
        self.count += 1;
        self.worst = self.worst.max(deg);
        let last = self.bins.len() - 1;
        self.bins[((deg / ANGLE_BIN).ceil() as usize).min(last)] += 1;
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    pub fn worst(&self) -> f32 {
        self.worst
    }

    /// An upper bound (within 0.05°) of the `q` quantile.
    pub fn quantile(&self, q: f64) -> f32 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = (q.clamp(0.0, 1.0) * self.count as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return (i as f32 * ANGLE_BIN).min(self.worst);
            }
        }
        self.worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_bound_the_true_ones_closely() {
        let mut s = ErrorStats::default();
        for i in 1..=1000 {
            s.add(i, 0, i as f32 * 0.001);
        }
        assert!((s.mean() - 0.5005).abs() < 1e-6);
        assert_eq!(s.worst(), (1.0, 1000, 0));
        let p99 = s.quantile(0.99);
        assert!((0.99..=0.99 * 1.024).contains(&p99), "{p99}");
        assert_eq!(s.quantile(1.0), 1.0);
        let mut a = AngleStats::default();
        a.add([1.0, 0.0, 0.0], [1.0, 1.0, 0.0]);
        a.add([0.0, 0.0, 1.0], [0.0, 0.0, 2.0]);
        assert!((a.worst() - 45.0).abs() < 1e-4);
        assert!(a.quantile(0.5) <= 0.05);
    }
}
