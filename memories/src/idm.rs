//! IDM, the paper's incremental dynamic memory (Sec. III-C).
//!
//! - Expansion: a node whose V is at least λ from every cluster centre (by the
//!   symmetric KL of [`divergence`](crate::divergence)) starts a new cluster; otherwise
//!   the nearest cluster takes it and its centre V is recomputed, pooled over its nodes.
//! - Update (diversity rule): a cluster holds at most `capacity` (n_max) nodes. When a
//!   node arrives at a full cluster, the `capacity + 1` nodes are ranked by their
//!   distance to the recomputed centre (ties: older first); the
//!   k = round(similar_fraction · capacity) nearest are kept as its most similar nodes,
//!   the `capacity − k` farthest as its most diverse, and the one node between them, at
//!   rank k (0-based), is evicted.
//! - Optional bound on the number of clusters: past `max_clusters`, the two nearest
//!   clusters merge (the younger into the older) and the merged one is trimmed by the
//!   same rule.
//! - Sampling: each of the k clusters with probability 1/k (the paper's balance), or,
//!   with `balance_from_nodes` m > 1, with weight min(|c|, m), so a cluster of one
//!   stray frame is not replayed as often as a scene's full cluster; inside a cluster,
//!   node i with probability w_i / Σ w, w_i = max(ℓ_i, min_weight · mean ℓ) where ℓ_i is the
//!   node's last reconstruction loss (nodes never scored take the cluster's mean). With
//!   equal losses a node's probability is 1/(k·|c|): inversely proportional to its
//!   cluster's node count.

use imost_core::config::{BuildContext, MemoryConfig};
use imost_core::error::{require_at_least, require_non_negative, require_positive};
use imost_core::{ClusterSummary, ConfigError, ImageNode, Memory, MemoryEvent, NodeId};
use rand::distr::{Distribution, weighted::WeightedIndex};
use rand::{Rng, RngCore};

use crate::divergence::{Gaussian, Reduction, symmetric_kl};

/// `kind = "idm"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IdmConfig {
    /// Expansion threshold λ. Default 1.0, the paper's.
    pub lambda: f64,
    /// How channel divergences combine. Default "mean", so λ means the same whatever
    /// the feature extractor's channel count (the paper's λ ∈ [0.5, 1] then gives one
    /// cluster per scene on the five-scene walk).
    pub reduction: Reduction,
    /// Floor on σ, in feature units. Default 1e-3.
    pub sigma_floor: f64,
    /// Nodes per cluster, n_max. Default 20, the paper's.
    pub capacity: usize,
    /// Share of a full cluster kept as its most similar nodes; the rest are its most
    /// diverse. Default 0.5: the paper keeps "both", with no ratio given.
    pub similar_fraction: f64,
    /// Bound on the number of clusters (the nearest two merge past it). Default none.
    pub max_clusters: Option<usize>,
    /// Least sampling weight of a node, as a fraction of its cluster's mean loss, so a
    /// well-remembered node is still replayed. Default 0.1.
    pub min_weight: f64,
    /// Node count m from which a cluster takes a full share of the samples; a smaller
    /// cluster takes min(|c|, m)/m of one. Default 1: every cluster 1/k, the paper's
    /// balance. At `capacity` or above the draw is uniform over nodes, as a FIFO's.
    pub balance_from_nodes: usize,
}

impl Default for IdmConfig {
    fn default() -> Self {
        Self {
            lambda: 1.0,
            reduction: Reduction::Mean,
            sigma_floor: 1e-3,
            capacity: 20,
            similar_fraction: 0.5,
            max_clusters: None,
            min_weight: 0.1,
            balance_from_nodes: 1,
        }
    }
}

impl IdmConfig {
    pub(crate) fn validate(&self) -> Result<(), ConfigError> {
        require_positive("lambda", self.lambda)?;
        require_positive("sigma_floor", self.sigma_floor)?;
        require_at_least("capacity", self.capacity, 1)?;
        if !(0.0..=1.0).contains(&self.similar_fraction) {
            return Err(ConfigError::invalid(
                "similar_fraction",
                format!("must be in [0, 1], found {}", self.similar_fraction),
            ));
        }
        if let Some(bound) = self.max_clusters {
            require_at_least("max_clusters", bound, 1)?;
        }
        require_non_negative("min_weight", self.min_weight)?;
        require_at_least("balance_from_nodes", self.balance_from_nodes, 1)?;
        Ok(())
    }
}

#[imost_core::plugin(
    "idm",
    "the paper's incremental dynamic memory: new cluster when min D(V, V_c) ≥ λ, n_max per cluster, balanced loss-aware sampling"
)]
impl MemoryConfig for IdmConfig {
    fn build(&self, _: &BuildContext) -> Result<Box<dyn Memory>, ConfigError> {
        self.validate()?;
        Ok(Box::new(Idm::new(self.clone())))
    }
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Stored {
    node: ImageNode,
    gaussian: Gaussian,
    loss: Option<f32>,
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Cluster {
    id: usize,
    nodes: Vec<Stored>,
    centre: Gaussian,
}

/// The incremental dynamic memory.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Idm {
    config: IdmConfig,
    clusters: Vec<Cluster>,
    next_cluster: usize,
}

impl Idm {
    pub fn new(config: IdmConfig) -> Self {
        Self { config, clusters: Vec::new(), next_cluster: 0 }
    }

    fn distance(&self, a: &Gaussian, b: &Gaussian) -> f64 {
        symmetric_kl(a, b, self.config.reduction)
    }

    fn recentre(cluster: &mut Cluster, sigma_floor: f64) {
        if let Some(centre) =
            Gaussian::pooled(cluster.nodes.iter().map(|s| (&s.node.stats, s.node.stats.pixel_count)), sigma_floor)
        {
            cluster.centre = centre;
        }
    }

    /// Applies the diversity rule until the cluster at `index` fits its capacity.
    fn trim(&mut self, index: usize, events: &mut Vec<MemoryEvent>) {
        let capacity = self.config.capacity;
        let keep_similar = ((self.config.similar_fraction * capacity as f64).round() as usize).min(capacity);
        while self.clusters[index].nodes.len() > capacity {
            let cluster = &self.clusters[index];
            let mut ranked: Vec<(f64, usize)> = cluster
                .nodes
                .iter()
                .enumerate()
                .map(|(i, s)| (symmetric_kl(&s.gaussian, &cluster.centre, self.config.reduction), i))
                .collect();
            // Ties: the older node (lower position) ranks nearer.
            ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let evicted = ranked[keep_similar].1;
            let cluster = &mut self.clusters[index];
            let removed = cluster.nodes.remove(evicted);
            events.push(MemoryEvent::Evicted { node: removed.node.id, cluster: cluster.id });
            Self::recentre(cluster, self.config.sigma_floor);
        }
    }

    /// Merges the two nearest clusters while there are more than `max_clusters`.
    fn enforce_bound(&mut self, events: &mut Vec<MemoryEvent>) {
        let Some(bound) = self.config.max_clusters else {
            return;
        };
        while self.clusters.len() > bound {
            let mut best: Option<(f64, usize, usize)> = None;
            for i in 0..self.clusters.len() {
                for j in i + 1..self.clusters.len() {
                    let d = self.distance(&self.clusters[i].centre, &self.clusters[j].centre);
                    if best.is_none_or(|(bd, _, _)| d < bd) {
                        best = Some((d, i, j));
                    }
                }
            }
            let Some((distance, into, from)) = best else {
                return;
            };
            let merged = self.clusters.remove(from);
            events.push(MemoryEvent::Merged { from: merged.id, into: self.clusters[into].id, distance });
            let target = &mut self.clusters[into];
            target.nodes.extend(merged.nodes);
            // Oldest first, so the tie rule stays "older ranks nearer".
            target.nodes.sort_by_key(|s| s.node.id);
            Self::recentre(target, self.config.sigma_floor);
            self.trim(into, events);
        }
    }

    /// Each cluster's share of the samples (not normalised): min(|c|, m).
    fn cluster_shares(&self) -> Vec<f64> {
        self.clusters.iter().map(|c| c.nodes.len().min(self.config.balance_from_nodes) as f64).collect()
    }

    /// Sampling weights of the nodes of one cluster (not normalised).
    fn weights(&self, cluster: &Cluster) -> Vec<f64> {
        let scored: Vec<f64> = cluster.nodes.iter().filter_map(|s| s.loss).map(f64::from).collect();
        if scored.is_empty() {
            return vec![1.0; cluster.nodes.len()];
        }
        let mean = scored.iter().sum::<f64>() / scored.len() as f64;
        if mean <= 0.0 {
            return vec![1.0; cluster.nodes.len()];
        }
        cluster.nodes.iter().map(|s| s.loss.map_or(mean, f64::from).max(self.config.min_weight * mean)).collect()
    }
}

impl Memory for Idm {
    fn insert(&mut self, node: ImageNode) -> Vec<MemoryEvent> {
        if node.stats.pixel_count == 0 {
            return vec![MemoryEvent::Dropped {
                node: node.id,
                reason: "no traversable pixels, so V is undefined".into(),
            }];
        }
        let gaussian = Gaussian::of(&node.stats, self.config.sigma_floor);
        let nearest = self
            .clusters
            .iter()
            .enumerate()
            .map(|(i, c)| (self.distance(&gaussian, &c.centre), i))
            .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let id = node.id;
        let mut events = Vec::new();
        match nearest {
            Some((distance, index)) if distance < self.config.lambda => {
                let cluster = &mut self.clusters[index];
                cluster.nodes.push(Stored { node, gaussian, loss: None });
                events.push(MemoryEvent::Joined { node: id, cluster: cluster.id, distance: Some(distance) });
                Self::recentre(cluster, self.config.sigma_floor);
                self.trim(index, &mut events);
            }
            _ => {
                let cluster_id = self.next_cluster;
                self.next_cluster += 1;
                self.clusters.push(Cluster {
                    id: cluster_id,
                    centre: gaussian.clone(),
                    nodes: vec![Stored { node, gaussian, loss: None }],
                });
                events.push(MemoryEvent::NewCluster { node: id, cluster: cluster_id });
                self.enforce_bound(&mut events);
            }
        }
        events
    }

    fn sample(&self, count: usize, rng: &mut dyn RngCore) -> Vec<&ImageNode> {
        if self.clusters.is_empty() {
            return Vec::new();
        }
        let weights: Vec<Vec<f64>> = self.clusters.iter().map(|c| self.weights(c)).collect();
        // Equal shares are a uniform draw, so the paper's default consumes the generator
        // exactly as it always has.
        let shares = self.cluster_shares();
        let by_share = match self.config.balance_from_nodes {
            1 => None,
            _ => WeightedIndex::new(&shares).ok(),
        };
        (0..count)
            .map(|_| {
                let c = match &by_share {
                    Some(index) => index.sample(rng),
                    None => rng.random_range(0..self.clusters.len()),
                };
                let total: f64 = weights[c].iter().sum();
                let mut target = rng.random_range(0.0..1.0) * total;
                let mut chosen = weights[c].len() - 1;
                for (i, w) in weights[c].iter().enumerate() {
                    if target < *w {
                        chosen = i;
                        break;
                    }
                    target -= w;
                }
                &self.clusters[c].nodes[chosen].node
            })
            .collect()
    }

    fn report_losses(&mut self, losses: &[(NodeId, f32)]) {
        for &(id, loss) in losses {
            if !loss.is_finite() {
                continue;
            }
            if let Some(stored) = self.clusters.iter_mut().flat_map(|c| c.nodes.iter_mut()).find(|s| s.node.id == id) {
                stored.loss = Some(loss.max(0.0));
            }
        }
    }

    fn len(&self) -> usize {
        self.clusters.iter().map(|c| c.nodes.len()).sum()
    }

    fn clusters(&self) -> Vec<ClusterSummary> {
        self.clusters.iter().map(|c| ClusterSummary::of(c.id, c.nodes.iter().map(|s| &s.node))).collect()
    }

    fn memory_bytes(&self) -> usize {
        let gaussian = |g: &Gaussian| (g.mean.len() + g.var.len()) * std::mem::size_of::<f64>();
        self.clusters
            .iter()
            .map(|c| {
                gaussian(&c.centre) + c.nodes.iter().map(|s| s.node.bytes() + gaussian(&s.gaussian) + 8).sum::<usize>()
            })
            .sum()
    }

    fn sampling_distribution(&self) -> Vec<(NodeId, f64)> {
        let shares = self.cluster_shares();
        let all: f64 = shares.iter().sum();
        let mut out = Vec::with_capacity(self.len());
        for (cluster, share) in self.clusters.iter().zip(&shares) {
            let weights = self.weights(cluster);
            let total: f64 = weights.iter().sum();
            out.extend(cluster.nodes.iter().zip(&weights).map(|(s, w)| (s.node.id, w / total * share / all)));
        }
        out
    }

    fn save(&self, path: &std::path::Path) -> imost_core::Result<()> {
        crate::save_state(path, "idm", self)
    }

    fn load(&mut self, path: &std::path::Path) -> imost_core::Result<()> {
        let loaded: Self = crate::load_state(path, "idm")?;
        if loaded.config != self.config {
            return Err(imost_core::Error::parse(
                path,
                None,
                Some("config"),
                format!("the saved IDM was configured {:?}, this one {:?}", loaded.config, self.config),
            ));
        }
        *self = loaded;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Fifo;
    use crate::conformance::synthetic_node;
    use imost_core::init::rng_for;

    fn group_node(id: u64, group: usize) -> ImageNode {
        let wobble = ((id * 7919) % 11) as f32 / 110.0;
        synthetic_node(id, &[5.0 * group as f32 + wobble, 1.0 - wobble], 0.5, 32)
    }

    #[test]
    fn finds_the_k_groups_of_a_stream_over_a_range_of_lambda() {
        for lambda in [0.2, 0.5, 1.0, 5.0, 20.0] {
            let mut idm = Idm::new(IdmConfig { lambda, ..Default::default() });
            for id in 0..200u64 {
                idm.insert(group_node(id, (id / 50) as usize));
            }
            let clusters = idm.clusters();
            assert_eq!(clusters.len(), 4, "λ = {lambda}");
            for cluster in clusters {
                assert_eq!(
                    cluster.scenes.len(),
                    1,
                    "λ = {lambda}: cluster {} mixes groups {:?}",
                    cluster.id,
                    cluster.scenes
                );
                assert_eq!(cluster.nodes.len(), 20);
            }
        }
        // Far above the between-group divergence (25 per channel) everything is one cluster.
        let mut idm = Idm::new(IdmConfig { lambda: 100.0, ..Default::default() });
        for id in 0..200u64 {
            idm.insert(group_node(id, (id / 50) as usize));
        }
        assert_eq!(idm.clusters().len(), 1);
    }

    #[test]
    fn stays_balanced_under_an_imbalanced_stream_where_fifo_does_not() {
        let mut idm = Idm::new(IdmConfig::default());
        let mut fifo = Fifo::new(40);
        for id in 0..220u64 {
            let group = usize::from(id % 11 == 10); // ten of group 0 for each of group 1
            idm.insert(group_node(id, group));
            fifo.insert(group_node(id, group));
        }
        let sizes: Vec<usize> = idm.clusters().iter().map(|c| c.nodes.len()).collect();
        assert_eq!(sizes, vec![20, 20]);
        let share_of_rare = |memory: &dyn Memory| {
            let draws = memory.sample(10_000, &mut rng_for(4, "balance"));
            draws.iter().filter(|n| n.scene == "g5").count() as f64 / draws.len() as f64
        };
        let (idm_share, fifo_share) = (share_of_rare(&idm), share_of_rare(&fifo));
        assert!((idm_share - 0.5).abs() < 0.03, "IDM replays the rare scene half the time: {idm_share}");
        assert!(fifo_share < 0.15, "FIFO replays it at its stream rate: {fifo_share}");
    }

    #[test]
    fn a_stray_frame_takes_a_share_by_its_size_from_balance_from_nodes() {
        // Twenty frames of one scene and one stray frame: two clusters.
        let stray_share = |balance_from_nodes: usize| {
            let mut idm = Idm::new(IdmConfig { balance_from_nodes, ..Default::default() });
            for id in 0..20u64 {
                idm.insert(group_node(id, 0));
            }
            idm.insert(group_node(20, 3));
            assert_eq!(idm.clusters().len(), 2);
            let p: f64 = idm.sampling_distribution().iter().filter(|(id, _)| *id == 20).map(|(_, p)| p).sum();
            let total: f64 = idm.sampling_distribution().iter().map(|(_, p)| p).sum();
            assert!((total - 1.0).abs() < 1e-9, "m = {balance_from_nodes}: {total}");
            let draws = idm.sample(20_000, &mut rng_for(7, "stray"));
            let drawn = draws.iter().filter(|n| n.id == 20).count() as f64 / draws.len() as f64;
            assert!((drawn - p).abs() < 0.015, "m = {balance_from_nodes}: drew {drawn}, distribution {p}");
            p
        };
        assert!((stray_share(1) - 0.5).abs() < 1e-9, "the paper's 1/k");
        assert!((stray_share(5) - 1.0 / 6.0).abs() < 1e-9, "1 : 5");
        assert!((stray_share(20) - 1.0 / 21.0).abs() < 1e-9, "uniform over the 21 nodes");
    }

    #[test]
    fn a_full_cluster_evicts_the_node_between_its_similar_and_diverse_halves() {
        let mut idm = Idm::new(IdmConfig { lambda: 1e9, capacity: 4, similar_fraction: 0.5, ..Default::default() });
        let means = [0.0f32, 0.1, 0.2, 1.0, 2.0];
        let mut events = Vec::new();
        for (id, m) in means.iter().enumerate() {
            events = idm.insert(synthetic_node(id as u64, &[*m], 1.0, 8));
        }
        // Centre mean 0.66: distances rank 1.0, 0.2, 0.1, 0.0, 2.0. Keep the two nearest
        // (1.0, 0.2) and the two farthest (0.0, 2.0); evict rank 2, the node at 0.1.
        assert!(matches!(events[0], MemoryEvent::Joined { node: 4, cluster: 0, distance: Some(_) }));
        assert_eq!(events[1], MemoryEvent::Evicted { node: 1, cluster: 0 });
        assert_eq!(idm.clusters()[0].nodes, vec![0, 2, 3, 4]);
    }

    #[test]
    fn the_cluster_bound_merges_the_two_nearest() {
        let mut idm = Idm::new(IdmConfig { max_clusters: Some(2), ..Default::default() });
        for id in 0..30u64 {
            // Groups at 0, 5 and 40: the first two merge when the third appears.
            let group = [0usize, 1, 8][(id / 10) as usize];
            let events = idm.insert(group_node(id, group));
            if id == 20 {
                assert!(events.iter().any(|e| matches!(e, MemoryEvent::Merged { from: 1, into: 0, .. })), "{events:?}");
            }
        }
        let clusters = idm.clusters();
        assert_eq!(clusters.iter().map(|c| c.id).collect::<Vec<_>>(), vec![0, 2]);
        assert!(clusters.iter().all(|c| c.nodes.len() <= 20));
    }

    #[test]
    fn losses_steer_sampling_inside_a_cluster() {
        let mut idm = Idm::new(IdmConfig::default());
        for id in 0..4u64 {
            idm.insert(group_node(id, 0));
        }
        idm.report_losses(&[(0, 0.9), (1, 0.1), (2, 0.0)]);
        let p: Vec<f64> = idm.sampling_distribution().iter().map(|(_, p)| *p).collect();
        // Node 3 unscored takes the mean 1/3; node 2 is floored at 0.1 · mean.
        let mean = (0.9 + 0.1 + 0.0) / 3.0;
        let w = [0.9, 0.1, 0.1 * mean, mean];
        let total: f64 = w.iter().sum();
        for (got, want) in p.iter().zip(w.iter().map(|w| w / total)) {
            assert!((got - want).abs() < 1e-6, "{p:?}");
        }
    }

    #[test]
    fn absurd_settings_are_config_errors() {
        let ctx = BuildContext { seed: 0, feature_channels: 4 };
        let key = |config: IdmConfig| config.build(&ctx).err().map(|e| e.key);
        assert_eq!(key(IdmConfig { lambda: 0.0, ..Default::default() }), Some("lambda".into()));
        assert_eq!(key(IdmConfig { capacity: 0, ..Default::default() }), Some("capacity".into()));
        assert_eq!(key(IdmConfig { similar_fraction: 1.5, ..Default::default() }), Some("similar_fraction".into()));
        assert_eq!(key(IdmConfig { max_clusters: Some(0), ..Default::default() }), Some("max_clusters".into()));
        assert_eq!(key(IdmConfig { balance_from_nodes: 0, ..Default::default() }), Some("balance_from_nodes".into()));
    }
}
