//! Frames of several free-running cameras grouped into synchronized sets by
//! their capture timestamps: a set is one frame per camera, all within half
//! a frame period of each other; a frame that cannot join a complete set is
//! dropped and counted, and each camera's offset from its sets' median time
//! (the skew) is reported.

use solver::image::GrayImage;

/// One camera's frame.
#[derive(Clone, Debug)]
pub struct TimedFrame {
    /// Capture time, microseconds (the driver's clock, common to the cameras).
    pub capture_time_us: u64,
    /// The image.
    pub image: GrayImage,
}

/// A complete set.
#[derive(Clone, Debug)]
pub struct GroupedSet {
    /// The set's time: the median of its frames', microseconds.
    pub capture_time_us: u64,
    /// One image per present camera: `(camera index, image)`, in camera
    /// order.
    pub images: Vec<(usize, GrayImage)>,
}

/// Counters of a [`Grouper`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GroupingStats {
    /// Complete sets formed.
    pub sets: u64,
    /// Frames dropped because no complete set could hold them.
    pub dropped_frames: u64,
    /// Per camera, the mean and the largest |offset| from its sets' median
    /// time, microseconds.
    pub skew_mean_us: Vec<f64>,
    /// Per camera, the largest |offset|, microseconds.
    pub skew_max_us: Vec<u64>,
}

/// Groups frames as they arrive (see the module documentation).
pub struct Grouper {
    tolerance_us: u64,
    /// Cameras still delivering (one that vanished no longer holds sets up).
    present: Vec<bool>,
    /// Most frames a camera may wait for the others (two seconds' worth).
    max_waiting: usize,
    queues: Vec<std::collections::VecDeque<TimedFrame>>,
    skew_sum_us: Vec<f64>,
    stats: GroupingStats,
}

impl Grouper {
    /// For `cameras` cameras at `frame_rate_hz`.
    #[must_use]
    pub fn new(cameras: usize, frame_rate_hz: f64) -> Self {
        Self {
            tolerance_us: (0.5e6 / frame_rate_hz.max(1e-3)) as u64,
            max_waiting: (2.0 * frame_rate_hz).ceil().max(2.0) as usize,
            queues: vec![std::collections::VecDeque::new(); cameras],
            present: vec![true; cameras],
            skew_sum_us: vec![0.0; cameras],
            stats: GroupingStats {
                skew_mean_us: vec![0.0; cameras],
                skew_max_us: vec![0; cameras],
                ..GroupingStats::default()
            },
        }
    }

    /// Camera `camera` is gone (unplugged, failed): the others' sets go on
    /// without it.
    pub fn remove_camera(&mut self, camera: usize) {
        if let Some(present) = self.present.get_mut(camera) {
            *present = false;
        }
        if let Some(queue) = self.queues.get_mut(camera) {
            queue.clear();
        }
    }

    /// The counters so far.
    #[must_use]
    pub fn stats(&self) -> &GroupingStats {
        &self.stats
    }

    /// Takes camera `camera`'s next frame; the sets it completes, oldest
    /// first.
    pub fn push(&mut self, camera: usize, frame: TimedFrame) -> Vec<GroupedSet> {
        if !self.present.get(camera).copied().unwrap_or(false) {
            return Vec::new();
        }
        let Some(queue) = self.queues.get_mut(camera) else {
            return Vec::new();
        };
        queue.push_back(frame);
        if queue.len() > self.max_waiting {
            // The others have stopped: keep the newest frames only.
            queue.pop_front();
            self.stats.dropped_frames += 1;
        }
        let mut sets = Vec::new();
        let present = self.present.clone();
        if !present.contains(&true) {
            return Vec::new();
        }
        while self
            .queues
            .iter()
            .zip(&present)
            .all(|(q, &p)| !p || !q.is_empty())
        {
            // (camera, time) of each present camera's oldest frame.
            let fronts: Vec<(usize, u64)> = self
                .queues
                .iter()
                .enumerate()
                .filter(|(c, _)| present[*c])
                .filter_map(|(c, q)| q.front().map(|f| (c, f.capture_time_us)))
                .collect();
            let newest = fronts.iter().map(|&(_, t)| t).max().unwrap_or(0);
            // A front older than the newest by more than the tolerance can
            // never be in a complete set: its set's other frames are gone.
            let mut dropped = false;
            for queue in &mut self.queues {
                if queue
                    .front()
                    .is_some_and(|f| f.capture_time_us + self.tolerance_us < newest)
                {
                    queue.pop_front();
                    self.stats.dropped_frames += 1;
                    dropped = true;
                }
            }
            if dropped {
                continue;
            }
            let mut times: Vec<u64> = fronts.iter().map(|&(_, t)| t).collect();
            times.sort_unstable();
            let median = times[times.len() / 2];
            let images = fronts
                .iter()
                .filter_map(|&(c, _)| Some((c, self.queues[c].pop_front()?.image)))
                .collect();
            self.stats.sets += 1;
            for &(camera, time) in &fronts {
                let offset = time.abs_diff(median);
                self.skew_sum_us[camera] += offset as f64;
                self.stats.skew_mean_us[camera] = self.skew_sum_us[camera] / self.stats.sets as f64;
                self.stats.skew_max_us[camera] = self.stats.skew_max_us[camera].max(offset);
            }
            sets.push(GroupedSet {
                capture_time_us: median,
                images,
            });
        }
        sets
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(time_us: u64) -> TimedFrame {
        TimedFrame {
            capture_time_us: time_us,
            image: GrayImage::new(2, 2),
        }
    }

    #[test]
    fn frames_within_half_a_period_form_sets_and_strays_are_dropped() {
        // 25 frames/s: 40 ms period, 20 ms tolerance.
        let mut grouper = Grouper::new(3, 25.0);
        let mut sets = Vec::new();
        for k in 0..10_u64 {
            let t = k * 40_000;
            // Camera 1 lags by 3 ms; camera 2 misses frame 4.
            sets.extend(grouper.push(0, frame(t)));
            sets.extend(grouper.push(1, frame(t + 3_000)));
            if k != 4 {
                sets.extend(grouper.push(2, frame(t + 1_000)));
            }
        }
        assert_eq!(sets.len(), 9, "every frame time but the incomplete one");
        assert!(
            sets.windows(2)
                .all(|w| w[0].capture_time_us < w[1].capture_time_us)
        );
        let stats = grouper.stats();
        assert_eq!(stats.sets, 9);
        assert_eq!(
            stats.dropped_frames, 2,
            "cameras 0 and 1 of the incomplete set"
        );
        // The median of (0, 3, 1) ms offsets is 1 ms: camera 1 is 2 ms late.
        assert_eq!(stats.skew_max_us, vec![1_000, 2_000, 0]);
    }

    #[test]
    fn the_others_go_on_when_a_camera_vanishes() {
        let mut grouper = Grouper::new(3, 25.0);
        let mut sets = Vec::new();
        for k in 0..6_u64 {
            let t = k * 40_000;
            sets.extend(grouper.push(0, frame(t)));
            sets.extend(grouper.push(1, frame(t)));
            if k == 3 {
                grouper.remove_camera(2);
            }
            sets.extend(grouper.push(2, frame(t)));
        }
        assert_eq!(sets.len(), 6);
        assert_eq!(sets[2].images.len(), 3);
        let cameras: Vec<usize> = sets[5].images.iter().map(|(c, _)| *c).collect();
        assert_eq!(cameras, vec![0, 1]);
    }

    #[test]
    fn a_camera_that_stops_holds_no_memory_but_its_own_queue() {
        let mut grouper = Grouper::new(2, 25.0);
        let mut sets = 0;
        for k in 0..100_u64 {
            sets += grouper.push(0, frame(k * 40_000)).len();
        }
        assert_eq!(sets, 0);
        // The other camera comes back late: the old frames are dropped.
        sets += grouper.push(1, frame(99 * 40_000)).len();
        assert_eq!(sets, 1);
        assert_eq!(grouper.stats().dropped_frames, 99);
    }
}
