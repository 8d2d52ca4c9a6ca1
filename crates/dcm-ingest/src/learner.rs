//! Learning: the data rule of Algorithm 1 (line alg:collected_Data: a reading R_ij >= psi
//! becomes the sample ((x_i, x_j), R_ij - eps)) applied to the scenario's online GP
//! (Sec. III-B; bounded active set with merge and LRU eviction, all in
//! [`dcm_core::gp::OnlineGp`]).
//!
//! Every sample the rule accepts goes to a [`RecordSink`] (the sample log) *before* it is
//! offered to the GP, and a replay offers the logged records through the same
//! [`DataRule::offer`] path, so a restarted ingest rebuilds the same GP: the same records in
//! the same order give the same inputs, labels and counts.

use dcm_config::{GateCounts, Implausible};
use dcm_core::data::{DataRule, DataRuleExt, IngestCounts};
use dcm_core::gp::{GpError, GpParams, OnlineGp};
use dcm_core::noise::{LinkNoiseTable, NoiseEstimate};

use crate::gate::RecordGate;
use crate::pairing::PairedSample;
use crate::samplelog::{LogRecord, SampleLog};

/// Where accepted samples are persisted.
pub trait RecordSink {
    /// Takes one accepted sample.
    fn append(&mut self, rec: &LogRecord);
}

impl RecordSink for SampleLog {
    fn append(&mut self, rec: &LogRecord) {
        SampleLog::append(self, rec);
    }
}

impl RecordSink for Vec<LogRecord> {
    fn append(&mut self, rec: &LogRecord) {
        self.push(*rec);
    }
}

/// What happened to one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Accepted, persisted and offered to the GP.
    Learned,
    /// R < psi: not learned from.
    BelowPsi,
    /// Non-finite reading or position: dropped.
    Rejected,
    /// Accepted and persisted, but the GP update failed numerically (counted).
    GpFailed,
    /// Failed a plausibility gate ([`RecordGate`]): counted, neither logged nor learned.
    Implausible(Implausible),
}

/// The data rule and the GP.
#[derive(Clone)]
pub struct Learner {
    rule: DataRule,
    gp: OnlineGp,
    counts: IngestCounts,
    learned: u64,
    replayed: u64,
    gp_errors: u64,
    last_gp_error: Option<GpError>,
    gate: Option<RecordGate>,
    gated_live: GateCounts,
    gated_replay: GateCounts,
    admitted: u64,
    deferred: u64,
    /// Per directed link, the noise estimate of the replayed records (`gp.noise_estimate`).
    replay_noise: LinkNoiseTable,
}

impl Learner {
    /// An empty GP with `params` (validated by [`OnlineGp::new`]).
    pub fn new(rule: DataRule, params: GpParams) -> Result<Self, GpError> {
        Ok(Self {
            rule,
            gp: OnlineGp::new(params, 1)?,
            counts: IngestCounts::default(),
            learned: 0,
            replayed: 0,
            gp_errors: 0,
            last_gp_error: None,
            gate: None,
            gated_live: GateCounts::default(),
            gated_replay: GateCounts::default(),
            admitted: 0,
            deferred: 0,
            replay_noise: LinkNoiseTable::new(0, NoiseEstimate::Fixed),
        })
    }

    /// Sizes the replay's per-link noise estimates for a team of `n_robots`
    /// (`gp.noise_estimate`; allocates, call at start-up). Without it, or with the fixed
    /// estimate, replayed records get `gp.noise_var`.
    pub fn with_replay_noise(mut self, n_robots: usize) -> Self {
        self.replay_noise = LinkNoiseTable::new(n_robots, self.gp.params().noise_estimate);
        self
    }

    /// The same learner with a plausibility gate in front of the sink and the GP, live and
    /// on replay.
    pub fn with_gate(mut self, gate: RecordGate) -> Self {
        self.gate = Some(gate);
        self
    }

    /// Live samples the gate dropped (per receiving robot and reason).
    pub fn gated_live(&self) -> &GateCounts {
        &self.gated_live
    }

    /// Logged records the gate dropped on replay (per receiving robot and reason).
    pub fn gated_replay(&self) -> &GateCounts {
        &self.gated_replay
    }

    /// The data rule.
    pub fn rule(&self) -> &DataRule {
        &self.rule
    }

    /// The GP.
    pub fn gp(&self) -> &OnlineGp {
        &self.gp
    }

    /// The GP, mutable (for `alpha()`).
    pub fn gp_mut(&mut self) -> &mut OnlineGp {
        &mut self.gp
    }

    /// What the rule and the GP did with every sample so far (replayed ones included).
    pub fn counts(&self) -> &IngestCounts {
        &self.counts
    }

    /// Samples the GP learned from: replayed plus accepted since start (= records of the log).
    pub fn samples_total(&self) -> u64 {
        self.learned
    }

    /// Samples replayed from the log at start-up.
    pub fn replayed(&self) -> u64 {
        self.replayed
    }

    /// Failed GP updates.
    pub fn gp_errors(&self) -> u64 {
        self.gp_errors
    }

    /// The last GP failure.
    pub fn last_gp_error(&self) -> Option<&GpError> {
        self.last_gp_error.as_ref()
    }

    /// Applies the rule to a paired reading: accepted samples go to `sink`, then to the GP.
    pub fn ingest(&mut self, p: &PairedSample, sink: &mut impl RecordSink) -> Verdict {
        self.ingest_record(&LogRecord::from_paired(p), sink)
    }

    /// [`Learner::ingest`] on a record.
    pub fn ingest_record(&mut self, rec: &LogRecord, sink: &mut impl RecordSink) -> Verdict {
        match self.admit_record(rec) {
            Ok(()) => self.learn(rec, sink),
            Err(v) => v,
        }
    }

    /// The data rule and the gates on one paired reading, without learning: `Ok` with its
    /// record when it is accepted (finite, plausible, R >= psi; counted in
    /// [`Learner::admitted`]), to be learned later by [`Learner::learn`] (possibly merged with
    /// other readings of its link, [`crate::merge`]); else the verdict, counted as by
    /// [`Learner::ingest`].
    pub fn admit(&mut self, p: &PairedSample) -> Result<LogRecord, Verdict> {
        let rec = LogRecord::from_paired(p);
        self.admit_record(&rec).map(|()| rec)
    }

    fn admit_record(&mut self, rec: &LogRecord) -> Result<(), Verdict> {
        if !rec.is_finite() {
            self.counts.rejected += 1;
            return Err(Verdict::Rejected);
        }
        if let Some(Err(why)) = self.gate.as_ref().map(|g| g.check(rec)) {
            self.gated_live.count(rec.rx, why);
            return Err(Verdict::Implausible(why));
        }
        if rec.rssi() < self.rule.psi {
            self.counts.below_psi += 1;
            return Err(Verdict::BelowPsi);
        }
        self.admitted += 1;
        Ok(())
    }

    /// Readings accepted by the rule and the gates since start (live, not replayed).
    pub fn admitted(&self) -> u64 {
        self.admitted
    }

    /// Persists an accepted record (a reading, or the mean of several of one link) to `sink`,
    /// then offers it to the GP.
    pub fn learn(&mut self, rec: &LogRecord, sink: &mut impl RecordSink) -> Verdict {
        self.learn_weighted(rec, 1, sink)
    }

    /// [`Learner::learn`] of a record that is the mean of `weight` readings taken within the
    /// GP's merge radius of each other ([`crate::merge::LinkMerger::pop_weighted`]): the GP
    /// learns it as those readings (`OnlineGp::add_weighted`). The log keeps the one mean
    /// record, so a restart replays it with weight 1 (less certain than the live model, never
    /// more).
    pub fn learn_weighted(
        &mut self,
        rec: &LogRecord,
        weight: u32,
        sink: &mut impl RecordSink,
    ) -> Verdict {
        let noise = self.gp.params().noise_var;
        self.learn_with_noise(rec, weight, noise, sink)
    }

    /// [`Learner::learn_weighted`] with the per-reading noise variance of the record's link
    /// (dB^2; `crate::merge::LinkMerger::reading_noise`, `OnlineGp::add_with_noise`).
    pub fn learn_with_noise(
        &mut self,
        rec: &LogRecord,
        weight: u32,
        read_var: f64,
        sink: &mut impl RecordSink,
    ) -> Verdict {
        sink.append(rec);
        self.apply(rec, weight, read_var)
    }

    /// Persists an accepted record without offering it to the GP (shutdown: a restart
    /// replays it); it counts in [`Learner::samples_total`] like any record of the log.
    pub fn persist_only(&mut self, rec: &LogRecord, sink: &mut impl RecordSink) {
        sink.append(rec);
        self.learned += 1;
        self.deferred += 1;
    }

    /// Records persisted by [`Learner::persist_only`] (in the log, not in this run's GP).
    pub fn deferred(&self) -> u64 {
        self.deferred
    }

    /// Offers a logged record (start-up replay) through the same path as a live sample; the
    /// gate applies first (a forged or implausible record in an old log is counted and
    /// skipped, not learned).
    pub fn replay(&mut self, rec: &LogRecord) -> Verdict {
        if let Some(Err(why)) = self.gate.as_ref().map(|g| g.check(rec)) {
            self.gated_replay.count(rec.rx, why);
            return Verdict::Implausible(why);
        }
        self.replayed += 1;
        let read_var = self.replay_noise_of(rec);
        self.apply(rec, 1, read_var)
    }

    /// The noise of a replayed record: its link's estimate from the records replayed so far
    /// (the log keeps merged means; a mean of w readings scatters as their noise over w,
    /// which is the noise the live model gave it), or `gp.noise_var`.
    fn replay_noise_of(&mut self, rec: &LogRecord) -> f64 {
        let (tx, rx) = (usize::from(rec.tx), usize::from(rec.rx));
        self.replay_noise.push(tx, rx, rec.rssi());
        self.replay_noise
            .variance(tx, rx, self.gp.params().noise_var)
    }

    /// alpha = K^-1 y; call once per loop after the samples of the loop, not per sample.
    pub fn refresh(&mut self) {
        self.gp.refresh();
    }

    fn apply(&mut self, rec: &LogRecord, weight: u32, read_var: f64) -> Verdict {
        self.learned += 1;
        let before = self.counts;
        match self.rule.offer_with_noise(
            &mut self.gp,
            rec.tx_vec(),
            rec.rx_vec(),
            rec.rssi(),
            weight,
            read_var,
            &mut self.counts,
        ) {
            Ok(()) if self.counts.below_psi > before.below_psi => Verdict::BelowPsi,
            Ok(()) if self.counts.rejected > before.rejected => Verdict::Rejected,
            Ok(()) => Verdict::Learned,
            Err(e) => {
                self.gp_errors += 1;
                self.last_gp_error = Some(e);
                Verdict::GpFailed
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_core::noise::LinkNoise;

    fn rec(rssi: f32, x: f64) -> LogRecord {
        LogRecord {
            stamp_ns: 1,
            tx: 0,
            rx: 1,
            rssi_db: rssi,
            tx_pos: [x, 0.0],
            rx_pos: [0.0, 1.0],
        }
    }

    #[test]
    fn rule_filters_before_the_sink_and_labels_are_r_minus_eps() {
        let rule = DataRule {
            eps: -25.0,
            psi: -30.0,
            ..DataRule::default()
        };
        let mut l = Learner::new(rule, GpParams::default()).unwrap();
        let mut sink: Vec<LogRecord> = vec![];
        assert_eq!(
            l.ingest_record(&rec(-31.0, 0.0), &mut sink),
            Verdict::BelowPsi
        );
        assert_eq!(
            l.ingest_record(&rec(-30.0, 0.0), &mut sink),
            Verdict::Learned
        );
        assert_eq!(
            l.ingest_record(&rec(f32::NAN, 1.0), &mut sink),
            Verdict::Rejected
        );
        let mut bad = rec(-20.0, 1.0);
        bad.rx_pos[1] = f64::INFINITY;
        assert_eq!(l.ingest_record(&bad, &mut sink), Verdict::Rejected);
        assert_eq!(
            l.ingest_record(&rec(-20.0, 2.0), &mut sink),
            Verdict::Learned
        );
        assert_eq!(sink.len(), 2);
        assert_eq!(l.samples_total(), 2);
        assert_eq!(l.gp().labels(), &[-5.0, 5.0]);
        assert_eq!(l.gp().inputs()[1], [2.0, 0.0, 0.0, 1.0]);
        let c = l.counts();
        assert_eq!((c.below_psi, c.rejected, c.appended), (1, 2, 2));
    }

    /// A replay estimates each link's noise from its logged records as the live merger does
    /// from its readings (an independent `LinkNoise` fed the same sequence gives every
    /// record's noise; records at one input merge, so the point's per-reading noise is their
    /// mean), and with the fixed estimate every record gets `gp.noise_var`.
    #[test]
    fn a_replay_re_estimates_each_links_noise_from_its_records() {
        let rule = DataRule {
            eps: -25.0,
            psi: -30.0,
            ..DataRule::default()
        };
        let est = NoiseEstimate::PerLink {
            lag: 2,
            window: 50,
            min_diffs: 10,
            confidence: 1.28,
            min_var: 0.5,
            max_var: 30.0,
        };
        let params = GpParams {
            merge_radius: 0.01,
            count_cap: 1000,
            noise_estimate: est,
            ..GpParams::default()
        };
        let mut l = Learner::new(rule, params).unwrap().with_replay_noise(2);
        let mut fixed = Learner::new(
            rule,
            GpParams {
                noise_estimate: NoiseEstimate::Fixed,
                ..params
            },
        )
        .unwrap()
        .with_replay_noise(2);
        let mut oracle = LinkNoise::default();
        let mut sum = 0.0;
        let k = 80;
        for t in 0..k {
            let r = -20.0 + if t % 3 == 0 { 1.5 } else { -0.5 };
            let rec = rec(r, 0.0);
            assert_eq!(l.replay(&rec), Verdict::Learned);
            assert_eq!(fixed.replay(&rec), Verdict::Learned);
            oracle.push(f64::from(r), &est);
            sum += oracle.variance(&est, params.noise_var);
        }
        assert_eq!(l.gp().len(), 1);
        let want = sum / f64::from(k);
        assert!((l.gp().reading_noise()[0] - want).abs() < 1e-9 * want);
        assert!(l.gp().reading_noise()[0] < 0.5 * params.noise_var);
        assert_eq!(fixed.gp().reading_noise(), &[params.noise_var]);
        // A record of a robot outside the team gets the fallback.
        let mut far = rec(-20.0, 5.0);
        far.tx = 9;
        assert_eq!(l.replay(&far), Verdict::Learned);
        assert_eq!(l.gp().reading_noise()[1], params.noise_var);
    }

    /// The merger's weighted samples of standing links teach the GP what their readings
    /// would one by one (same counts, labels and posterior), log one record per sample, and
    /// a coarsened sample counts once.
    #[test]
    fn weighted_samples_of_standing_links_learn_as_their_readings() {
        use crate::merge::LinkMerger;
        let rule = DataRule {
            eps: -25.0,
            psi: -30.0,
            ..DataRule::default()
        };
        let params = GpParams {
            merge_radius: 0.01,
            count_cap: 64,
            ..GpParams::default()
        };
        let mut merged = Learner::new(rule, params).unwrap();
        let mut single = Learner::new(rule, params).unwrap();
        let mut m = LinkMerger::new(2, params.merge_radius);
        let (mut log_m, mut log_s): (Vec<LogRecord>, Vec<LogRecord>) = (vec![], vec![]);
        // A standing pair read 9 times while the learner is busy (values exact in f32 and
        // their mean too), then once more after moving 5 cm.
        let readings: Vec<LogRecord> = (0..9).map(|k| rec(-20.0 - k as f32, 0.0)).collect();
        for r in &readings {
            m.offer(r);
            single.ingest_record(r, &mut log_s);
        }
        while let Some((r, w)) = m.pop_weighted() {
            merged.learn_weighted(&r, w, &mut log_m);
        }
        assert_eq!(log_m.len(), 2); // the first reading, then the mean of 8
        assert_eq!(merged.gp().counts(), single.gp().counts());
        assert_eq!(merged.gp().counts(), &[9]);
        assert!((merged.gp().labels()[0] - single.gp().labels()[0]).abs() < 1e-12);
        let q = [0.02, 0.0, 0.0, 1.02];
        let (a, b) = (merged.gp_mut().posterior(&q), single.gp_mut().posterior(&q));
        assert!((a.mean - b.mean).abs() < 1e-9 && (a.var - b.var).abs() < 1e-9);
        // A slot whose ends moved beyond the radius while it waited counts once.
        m.offer(&rec(-21.0, 1.0));
        m.offer(&rec(-22.0, 1.0));
        m.offer(&rec(-24.0, 1.05));
        let (_, w0) = m.pop_weighted().unwrap();
        let (r, w) = m.pop_weighted().unwrap();
        assert_eq!((w0, w), (1, 1));
        assert!((r.rssi() - -23.0).abs() < 1e-6);
    }
}
