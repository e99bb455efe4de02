//! Frame times: a rolling window for the on-screen readout, and the benchmark summary.

use std::collections::VecDeque;

/// The last `capacity` samples, in milliseconds.
#[derive(Debug, Clone)]
pub struct Rolling {
    capacity: usize,
    samples: VecDeque<f64>,
}

impl Rolling {
    pub fn new(capacity: usize) -> Self {
        Rolling {
            capacity: capacity.max(1),
            samples: VecDeque::with_capacity(capacity.max(1)),
        }
    }

    pub fn push(&mut self, ms: f64) {
        if !ms.is_finite() {
            return;
        }
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back(ms);
    }

    pub fn summary(&self) -> Option<Summary> {
        Summary::of(self.samples.iter().copied())
    }
}

/// Median, mean and worst of a set of samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    pub count: usize,
    pub median: f64,
    pub mean: f64,
    pub p95: f64,
    pub worst: f64,
}

impl Summary {
    /// `None` for no samples. The median of an even count is the mean of the middle two;
    /// p95 is the sample at rank ceil(0.95 n).
    pub fn of(samples: impl IntoIterator<Item = f64>) -> Option<Summary> {
        let mut v: Vec<f64> = samples.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n);
        Some(Summary {
            count: n,
            median,
            mean: v.iter().sum::<f64>() / n as f64,
            p95: v[rank - 1],
            worst: v[n - 1],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_of_odd_even_and_empty() {
        let s = Summary::of([3.0, 1.0, 2.0]).unwrap();
        assert_eq!((s.median, s.worst, s.mean, s.count), (2.0, 3.0, 2.0, 3));
        let s = Summary::of([4.0, 1.0, 2.0, 3.0]).unwrap();
        assert_eq!(s.median, 2.5);
        assert_eq!(Summary::of([]), None);
        assert_eq!(Summary::of([f64::NAN]), None);
        let s = Summary::of((1..=100).map(f64::from)).unwrap();
        assert_eq!(s.p95, 95.0);
    }

    #[test]
    fn rolling_keeps_the_last_samples() {
        let mut r = Rolling::new(3);
        assert!(r.summary().is_none());
        for x in [100.0, 1.0, 2.0, 3.0, f64::INFINITY] {
            r.push(x);
        }
        let s = r.summary().unwrap();
        assert_eq!((s.count, s.worst), (3, 3.0));
    }
}
