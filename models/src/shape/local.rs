//! Local cloud evidence at each voxel: what the clouds show near a point, for a head to read beside
//! the slot's global feature (the idea of Convolutional Occupancy Networks, Peng et al. 2020, without
//! the learnt encoder).
//!
//! Why: a head conditioned on one global code per slot (the slot state, the 8^3 cloud memory) has to
//! redraw every surface from that code; on its objects' own clouds it stays at IoU .60 on household A
//! and gains almost nothing from more views (lab/NOTEBOOK.md, Shapes). The voxels a cloud hit, read at
//! the grid's own resolution where the head is queried, tell it where the seen surfaces are.
//!
//! The evidence is the set of voxels of the head's 32^3 grid that cloud points fell in (each cloud
//! centred on its detection's offset, as [`super::clouds`] does), each with a belief in [0, 1], turned
//! into [`LOCAL_WIDTH`] values per voxel: the largest belief of a hit within a Chebyshev distance of
//! 0, 1, 2, 4 and 8 voxels, and of one above and one below it in its column (the voxel's 3 x 3
//! neighbourhood of columns). No learnt parameters.

use candle_core::Tensor;
use obm_world::observation::Detection;
use obm_world::sim::occupancy::{GRID_RESOLUTION, OccupancyGrid};

/// Voxels per axis of the evidence: the head's grid.
const N: usize = GRID_RESOLUTION;
/// Voxels of the grid.
pub const CELLS: usize = N * N * N;
/// The Chebyshev radii (voxels) of the nearness features.
const RADII: [i32; 5] = [0, 1, 2, 4, 8];
/// Values per voxel: one per radius, then "a hit above" and "a hit below".
pub const LOCAL_WIDTH: usize = RADII.len() + 2;

/// A voxel a cloud hit, (x, y, z) on the head's grid, with how much the memory still believes it (1
/// for a cloud's own hits).
pub type Hit = ([u8; 3], f32);

/// The voxels `detection`'s cloud hits, each once, the cloud centred on the detection's reported
/// offset (points outside the grid's cube are left out).
pub fn hits(detection: &Detection) -> Vec<Hit> {
    let Some(points) = detection.points.as_ref() else { return Vec::new() };
    let (x, y) = (detection.offset[0] as f32, detection.offset[1] as f32);
    let mut cells: Vec<usize> =
        points.iter().filter_map(|p| OccupancyGrid::cell_at(N, p[0] - x, p[1] - y, p[2])).collect();
    cells.sort_unstable();
    cells.dedup();
    cells.into_iter().map(|c| (coordinates(c), 1.0)).collect()
}

/// The union of two sets of hits, keeping the larger belief where both hold a voxel.
pub fn union(a: &[Hit], b: &[Hit]) -> Vec<Hit> {
    let mut all: Vec<Hit> = a.iter().chain(b).copied().collect();
    all.sort_by(|(p, u), (q, v)| p.cmp(q).then(v.total_cmp(u)));
    all.dedup_by(|later, earlier| later.0 == earlier.0);
    all
}

fn coordinates(cell: usize) -> [u8; 3] {
    [(cell % N) as u8, ((cell / N) % N) as u8, (cell / (N * N)) as u8]
}

/// The [`LOCAL_WIDTH`] values at one voxel: for each radius the largest belief of a hit within that
/// Chebyshev distance, then the largest of a hit above and of one below it in the 3 x 3 columns
/// around its own.
pub fn at(hits: &[Hit], cell: usize) -> [f32; LOCAL_WIDTH] {
    let [x, y, z] = coordinates(cell).map(i32::from);
    let mut out = [0f32; LOCAL_WIDTH];
    for &([hx, hy, hz], belief) in hits {
        let (dx, dy, dz) = ((i32::from(hx) - x).abs(), (i32::from(hy) - y).abs(), i32::from(hz) - z);
        let distance = dx.max(dy).max(dz.abs());
        for (value, &r) in out.iter_mut().zip(&RADII) {
            if distance <= r {
                *value = value.max(belief);
            }
        }
        if dx <= 1 && dy <= 1 && dz != 0 {
            let k = if dz > 0 { RADII.len() } else { RADII.len() + 1 };
            out[k] = out[k].max(belief);
        }
    }
    out
}

/// [`at`] at voxel centres `points` [N, P, 3] (training's sampled voxels), each row read on its own
/// hits: [N, P, [`LOCAL_WIDTH`]].
pub fn at_points(hits: &[&[Hit]], points: &Tensor) -> candle_core::Result<Tensor> {
    let xyz = points.to_vec3::<f32>()?;
    let (n, p) = (xyz.len(), xyz.first().map_or(0, Vec::len));
    if hits.len() != n {
        candle_core::bail!("{} lists of hits for {n} rows of points", hits.len());
    }
    let mut values = Vec::with_capacity(n * p * LOCAL_WIDTH);
    for (row_hits, row) in hits.iter().zip(&xyz) {
        for q in row {
            let cell = OccupancyGrid::cell_at(N, q[0], q[1], q[2])
                .ok_or_else(|| candle_core::Error::Msg(format!("{q:?} is off the head's grid")))?;
            values.extend(at(row_hits, cell));
        }
    }
    Tensor::from_vec(values, (n, p, LOCAL_WIDTH), points.device())
}

/// [`at`] for every voxel of the grid, voxel-major ([`CELLS`] x [`LOCAL_WIDTH`], x fastest). Each hit
/// stamps its belief on the voxels it is near (a cube per radius, then its columns), about 6,000
/// voxels a hit instead of every voxel visiting every hit.
pub fn features(hits: &[Hit]) -> Vec<f32> {
    let mut out = vec![0f32; CELLS * LOCAL_WIDTH];
    let mut stamp = |x: i32, y: i32, z: i32, k: usize, belief: f32| {
        let n = N as i32;
        if (0..n).contains(&x) && (0..n).contains(&y) && (0..n).contains(&z) {
            let value = &mut out[(x as usize + N * (y as usize + N * z as usize)) * LOCAL_WIDTH + k];
            *value = value.max(belief);
        }
    };
    for &(p, belief) in hits {
        let [hx, hy, hz] = p.map(i32::from);
        for (k, &r) in RADII.iter().enumerate() {
            for z in hz - r..=hz + r {
                for y in hy - r..=hy + r {
                    for x in hx - r..=hx + r {
                        stamp(x, y, z, k, belief);
                    }
                }
            }
        }
        for y in hy - 1..=hy + 1 {
            for x in hx - 1..=hx + 1 {
                for z in 0..hz {
                    stamp(x, y, z, RADII.len(), belief);
                }
                for z in hz + 1..N as i32 {
                    stamp(x, y, z, RADII.len() + 1, belief);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn index(x: usize, y: usize, z: usize) -> usize {
        x + N * (y + N * z)
    }

    #[test]
    fn one_hit_is_near_within_each_radius_and_above_or_below_in_its_columns() {
        let hits = [([10, 10, 10], 1.0)];
        let f = |p: (usize, usize, usize), k: usize| at(&hits, index(p.0, p.1, p.2))[k];
        assert_eq!(f((10, 10, 10), 0), 1.0);
        assert_eq!(f((11, 10, 10), 0), 0.0);
        assert_eq!(f((11, 9, 11), 1), 1.0, "diagonal neighbours are within 1");
        assert_eq!(f((12, 10, 10), 1), 0.0);
        assert_eq!(f((14, 6, 14), 3), 1.0);
        assert_eq!(f((18, 10, 10), 4), 1.0);
        assert_eq!(f((19, 10, 10), 4), 0.0);
        // The hit is above (10, 10, 3) and (11, 11, 3), not above (12, 10, 3), and below (10, 10, 20).
        assert_eq!(f((10, 10, 3), 5), 1.0);
        assert_eq!(f((11, 11, 3), 5), 1.0);
        assert_eq!(f((12, 10, 3), 5), 0.0);
        assert_eq!(f((10, 10, 3), 6), 0.0);
        assert_eq!(f((10, 10, 20), 6), 1.0);
        assert_eq!(f((10, 10, 10), 5) + f((10, 10, 10), 6), 0.0, "a voxel is not above itself");
        assert!(features(&[]).iter().all(|&v| v == 0.0));
    }

    #[test]
    fn the_whole_grid_is_each_voxel_read_alone() {
        // Hits at the grid's faces and corners too, where the stamps are clipped.
        let hits: Vec<Hit> = (0..40u32)
            .map(|i| ([(i * 7 % 32) as u8, (i * 13 % 32) as u8, (i * 29 % 32) as u8], 0.25 + (i % 4) as f32 / 4.0))
            .chain([([0, 0, 0], 0.5), ([31, 31, 31], 0.75)])
            .collect();
        let grid = features(&hits);
        assert_eq!(grid.len(), CELLS * LOCAL_WIDTH);
        for cell in 0..CELLS {
            assert_eq!(grid[cell * LOCAL_WIDTH..(cell + 1) * LOCAL_WIDTH], at(&hits, cell), "voxel {cell}");
        }
    }

    #[test]
    fn the_union_keeps_each_voxel_once_with_its_larger_belief() {
        let a = [([1, 2, 3], 0.5), ([4, 4, 4], 1.0)];
        let b = [([1, 2, 3], 0.75)];
        assert_eq!(union(&a, &b), vec![([1, 2, 3], 0.75), ([4, 4, 4], 1.0)]);
        let near = at(&[([1, 2, 3], 0.5), ([2, 2, 3], 0.25)], index(1, 2, 3));
        assert_eq!((near[0], near[1]), (0.5, 0.5), "the larger belief nearby");
    }
}
