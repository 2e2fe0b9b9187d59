//! NGU's intrinsic reward (Badia et al. 2020, arXiv 2002.06038, its Algorithm 1 and §2), as
//! an actor computes it for `--method ngu`: an episodic novelty from the k nearest neighbours
//! of the new state's embedding among the episode's earlier ones, scaled by a lifelong novelty
//! from RND's error.
//!
//! For an embedding f(x) and the episode's memory M (cleared when an episode starts):
//! the squared distances d² to its k nearest neighbours in M (all of M when it holds fewer)
//! update the running mean d²_m of such distances; each is normalised, d_n = d² / d²_m, put
//! through the cluster step max(d_n − ξ, 0) and the kernel K = ε / (d_n + ε); with
//! s = sqrt(Σ K) + c the episodic reward is r_ep = 1 / s, or 0 when s > s_max (the paper's
//! test is on s, c included); f(x) then joins M. RND's error err(x) updates its running mean μ
//! and (population) standard deviation σ; α = 1 + (err − μ) / σ (1 while σ is 0) and the
//! intrinsic reward is r_i = r_ep · min(max(α, 1), L).
//!
//! The running statistics are the actor's own, over all its episodes; the memory is one per
//! episode. The reward of a step is that of the state it leads to, whose embedding is compared
//! with those of the states before it (the episode's first observation seeds the memory).

/// The constants of the bonus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoveltyParams {
    /// Neighbours k.
    pub neighbours: usize,
    /// Cluster distance ξ.
    pub cluster_distance: f64,
    /// Kernel constant ε.
    pub kernel_epsilon: f64,
    /// Pseudo-count constant c.
    pub pseudo_count: f64,
    /// Largest similarity s_max before the episodic reward is 0.
    pub max_similarity: f64,
    /// Largest lifelong multiplier L.
    pub max_multiplier: f64,
}

/// NGU's values (its hyper-parameter table): k = 10, ξ = 0.008, c = 0.001, s_max = 8, L = 5,
/// and ε = 1e-4, the value of that table (public implementations use 1e-4 or 1e-3; the larger
/// ε lowers a novel state's reward about √10 times). The L-SA paper gives no NGU settings of
/// its own.
pub const NGU: NoveltyParams = NoveltyParams {
    neighbours: 10,
    cluster_distance: 0.008,
    kernel_epsilon: 1e-4,
    pseudo_count: 0.001,
    max_similarity: 8.0,
    max_multiplier: 5.0,
};

/// A running mean and population variance (Welford), in f64.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Moments {
    count: u64,
    mean: f64,
    m2: f64,
}

impl Moments {
    /// Adds one value.
    pub fn push(&mut self, x: f64) {
        self.count += 1;
        let delta = x - self.mean;
        self.mean += delta / self.count as f64;
        self.m2 += delta * (x - self.mean);
    }

    /// The mean of the values so far (0 before any).
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Their population standard deviation (0 before two).
    pub fn std(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            (self.m2 / self.count as f64).sqrt()
        }
    }
}

/// An actor's running statistics: of the squared neighbour distances and of RND's error.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NoveltyStats {
    /// d²_m: the squared distances to the k nearest neighbours.
    pub distances: Moments,
    /// RND's error.
    pub errors: Moments,
}

/// One step's bonus and its parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bonus {
    /// r_ep.
    pub episodic: f64,
    /// min(max(α, 1), L).
    pub multiplier: f64,
    /// r_i = r_ep · multiplier.
    pub intrinsic: f64,
}

/// The embeddings of one episode's states so far.
#[derive(Debug, Clone, Default)]
pub struct EpisodicMemory {
    embeddings: Vec<Vec<f32>>,
}

impl EpisodicMemory {
    /// Clears the memory for a new episode and stores its first state's embedding.
    pub fn start(&mut self, first: &[f32]) {
        self.embeddings.clear();
        self.embeddings.push(first.to_vec());
    }

    /// Embeddings stored.
    pub fn len(&self) -> usize {
        self.embeddings.len()
    }

    /// Whether none is stored.
    pub fn is_empty(&self) -> bool {
        self.embeddings.is_empty()
    }

    /// r_ep of `embedding` against the memory (0 for an empty one), updating the distance
    /// statistics; `embedding` then joins the memory.
    pub fn episodic(
        &mut self,
        embedding: &[f32],
        stats: &mut NoveltyStats,
        params: &NoveltyParams,
    ) -> f64 {
        let mut squared: Vec<f64> = self
            .embeddings
            .iter()
            .map(|e| {
                e.iter()
                    .zip(embedding)
                    .map(|(a, b)| f64::from(a - b).powi(2))
                    .sum()
            })
            .collect();
        self.embeddings.push(embedding.to_vec());
        if squared.is_empty() {
            return 0.0;
        }
        squared.sort_unstable_by(f64::total_cmp);
        squared.truncate(params.neighbours);
        for &d in &squared {
            stats.distances.push(d);
        }
        let mean = stats.distances.mean();
        let kernel: f64 = squared
            .iter()
            .map(|&d| {
                // All neighbours at distance 0 so far: every one is the same state.
                let normalised = if mean > 0.0 { d / mean } else { 0.0 };
                let clustered = (normalised - params.cluster_distance).max(0.0);
                params.kernel_epsilon / (clustered + params.kernel_epsilon)
            })
            .sum();
        let similarity = kernel.sqrt() + params.pseudo_count;
        if similarity > params.max_similarity {
            0.0
        } else {
            1.0 / similarity
        }
    }
}

/// The lifelong multiplier min(max(α, 1), L) of RND error `error`, after adding it to the
/// error statistics.
pub fn multiplier(error: f64, stats: &mut NoveltyStats, params: &NoveltyParams) -> f64 {
    stats.errors.push(error);
    let std = stats.errors.std();
    let alpha = if std > 0.0 {
        1.0 + (error - stats.errors.mean()) / std
    } else {
        1.0
    };
    alpha.clamp(1.0, params.max_multiplier)
}

/// The whole bonus of a state with embedding `embedding` and RND error `error`.
pub fn bonus(
    memory: &mut EpisodicMemory,
    embedding: &[f32],
    error: f64,
    stats: &mut NoveltyStats,
    params: &NoveltyParams,
) -> Bonus {
    let episodic = memory.episodic(embedding, stats, params);
    let multiplier = multiplier(error, stats, params);
    Bonus {
        episodic,
        multiplier,
        intrinsic: episodic * multiplier,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tolerance: f64) -> bool {
        (a - b).abs() <= tolerance * b.abs().max(1e-12)
    }

    /// Worked by hand, with NGU's constants (ε = 1e-4). Memory (0, 0), (3, 0), (0, 4); the
    /// new state (3, 4) is at squared distances 25, 16, 9: all three are neighbours (fewer
    /// than k = 10). Their running mean, from fresh statistics, is 50/3, so d_n = 1.5, 0.96,
    /// 0.54; the cluster step gives 1.492, 0.952, 0.532; K = 1e-4 / (d + 1e-4) =
    /// 6.70196e-5, 1.05031e-4, 1.87935e-4, Σ K = 3.59985e-4, s = √ΣK + 0.001 = 0.0199733,
    /// r_ep = 50.0669. RND errors 1 then 3: μ = 2, σ = 1, so α = 2 for the second and the
    /// multiplier is 2: r_i = 100.1338.
    #[test]
    fn the_bonus_of_a_small_case_worked_by_hand() {
        let mut stats = NoveltyStats::default();
        let mut memory = EpisodicMemory {
            embeddings: vec![vec![0.0, 0.0], vec![3.0, 0.0], vec![0.0, 4.0]],
        };
        assert_eq!(multiplier(1.0, &mut stats, &NGU), 1.0, "σ = 0: α = 1");
        let b = bonus(&mut memory, &[3.0, 4.0], 3.0, &mut stats, &NGU);
        assert!(close(stats.distances.mean(), 50.0 / 3.0, 1e-12));
        assert!(close(b.episodic, 50.0669, 1e-5), "{b:?}");
        assert!(close(b.multiplier, 2.0, 1e-12), "{b:?}");
        assert!(close(b.intrinsic, 100.1338, 1e-5), "{b:?}");
        assert_eq!(memory.len(), 4);
    }

    /// The cluster step is max(d_n − ξ, 0): a state at distance 0 of its only neighbour has
    /// K = ε / ε = 1 and r_ep = 1 / (1 + c); with min(d_n − ξ, 0), K would be ε / (ε − ξ) < 0
    /// and Σ K's square root undefined. A neighbour beyond ξ keeps d_n − ξ.
    #[test]
    fn the_cluster_step_is_a_max() {
        let mut stats = NoveltyStats::default();
        let mut memory = EpisodicMemory::default();
        memory.start(&[1.0, 1.0]);
        // First a neighbour at squared distance 4, so that d²_m = 4 …
        let far = memory.episodic(&[1.0, 3.0], &mut stats, &NGU);
        // … d_n = 1, clustered 0.992: K = 1e-4 / 0.9921, r_ep = 1 / (√K + c).
        let k: f64 = 1e-4 / (0.992 + 1e-4);
        assert!(close(far, 1.0 / (k.sqrt() + 0.001), 1e-12), "{far}");
        // The same state again: its nearest neighbour is at 0 and the other at 4 (d²_m is
        // now 8 / 3 after the two new distances 0 and 4): K = 1 + 1e-4 / (1.5 − 0.008 + 1e-4).
        let same = memory.episodic(&[1.0, 3.0], &mut stats, &NGU);
        let k: f64 = 1.0 + 1e-4 / (1.5 - 0.008 + 1e-4);
        assert!(close(same, 1.0 / (k.sqrt() + 0.001), 1e-12), "{same}");
    }

    /// Revisiting one state over and over makes its bonus fall (K ≈ 1 per copy, so
    /// r_ep ≈ 1 / √n), while a state far from all of them gets a far higher one.
    #[test]
    fn a_revisited_state_gets_a_falling_bonus_and_a_new_one_a_higher_one() {
        let mut stats = NoveltyStats::default();
        let mut memory = EpisodicMemory::default();
        memory.start(&[0.0; 4]);
        let mut bonuses = Vec::new();
        for _ in 0..10 {
            bonuses.push(memory.episodic(&[0.0; 4], &mut stats, &NGU));
        }
        assert!(
            bonuses.windows(2).all(|w| w[1] < w[0]),
            "falls at every revisit: {bonuses:?}"
        );
        let new = memory.episodic(&[5.0, -5.0, 5.0, -5.0], &mut stats, &NGU);
        assert!(new > 10.0 * bonuses[0], "{new} vs {bonuses:?}");
        // The first revisit has one neighbour at 0 (K = 1), the tenth k = 10 of them.
        assert!(close(bonuses[0], 1.0 / 1.001, 1e-12));
        assert!(close(bonuses[9], 1.0 / (10f64.sqrt() + 0.001), 1e-12));
    }

    /// The multiplier: α above L is cut to L (after fifty errors of 1 and one of 1.1, an
    /// error of 100 has α = 8.14), below 1 lifted to 1 (an error of 0 then has α = 0.79), and
    /// the similarity cap sets r_ep to 0.
    #[test]
    fn the_multiplier_is_clipped_and_the_similarity_capped() {
        let mut stats = NoveltyStats::default();
        for _ in 0..50 {
            multiplier(1.0, &mut stats, &NGU);
        }
        multiplier(1.1, &mut stats, &NGU);
        assert_eq!(multiplier(100.0, &mut stats, &NGU), 5.0);
        assert_eq!(multiplier(0.0, &mut stats, &NGU), 1.0);
        let tight = NoveltyParams {
            max_similarity: 1.0,
            ..NGU
        };
        let mut memory = EpisodicMemory::default();
        memory.start(&[0.0]);
        memory.embeddings.push(vec![0.0]);
        // Two neighbours at distance 0: s = √2 + c > 1.
        assert_eq!(memory.episodic(&[0.0], &mut stats, &tight), 0.0);
    }
}
