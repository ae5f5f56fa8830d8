//! The 2.5D elevation grid (thesis 5.1.2, 6.4): square cells over the dig area in the boom-base
//! frame, each with its count, min, max, mean and variance of the heights that fell in it
//! (Welford's update, so a cell never stores its points), and "never observed" explicit
//! (count 0). Allocated once at its size; an update allocates nothing.

/// Statistics of one cell.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Cell {
    /// Points merged.
    pub count: u32,
    /// Mean height, m.
    pub mean_m: f32,
    /// Sum of squared deviations (Welford), m².
    m2: f32,
    /// Lowest height, m.
    pub min_m: f32,
    /// Highest height, m.
    pub max_m: f32,
}

impl Cell {
    /// Sample variance of the heights, m² (0 below two points).
    pub fn variance_m2(&self) -> f32 {
        if self.count > 1 {
            self.m2 / (self.count - 1) as f32
        } else {
            0.0
        }
    }

    /// Whether anything was observed here.
    pub fn observed(&self) -> bool {
        self.count > 0
    }

    fn push(&mut self, z: f32) {
        if self.count == 0 {
            *self = Self {
                count: 1,
                mean_m: z,
                m2: 0.0,
                min_m: z,
                max_m: z,
            };
            return;
        }
        self.count += 1;
        let d = z - self.mean_m;
        self.mean_m += d / self.count as f32;
        self.m2 += d * (z - self.mean_m);
        self.min_m = self.min_m.min(z);
        self.max_m = self.max_m.max(z);
    }
}

/// Where a grid lies and how fine it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// x, y of the corner of cell (0, 0), m.
    pub origin_m: [f32; 2],
    /// Cell side, m (default 5 cm).
    pub cell_m: f32,
    /// Cells along x.
    pub cols: usize,
    /// Cells along y.
    pub rows: usize,
}

/// Why a grid cannot be made.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GridError {
    /// Cell size not finite and positive.
    #[error("cell size {0} m must be finite and > 0")]
    CellSize(f32),
    /// Too many cells.
    #[error("{cols} x {rows} cells is more than the limit of {max}; use a coarser cell or a smaller area")]
    TooLarge {
        /// Columns.
        cols: usize,
        /// Rows.
        rows: usize,
        /// Limit.
        max: usize,
    },
    /// No finite point to span.
    #[error("no finite point to build a grid over")]
    Empty,
}

/// Largest grid (cells), 4096 x 4096 at most: 200 m x 200 m at 5 cm.
pub const MAX_CELLS: usize = 16_000_000;

impl GridSpec {
    /// A grid covering `[x0, x1] x [y0, y1]`.
    pub fn covering(x0: f32, y0: f32, x1: f32, y1: f32, cell_m: f32) -> Result<Self, GridError> {
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(GridError::CellSize(cell_m));
        }
        let cols = (((x1 - x0) / cell_m).ceil().max(1.0)) as usize;
        let rows = (((y1 - y0) / cell_m).ceil().max(1.0)) as usize;
        if cols.saturating_mul(rows) > MAX_CELLS {
            return Err(GridError::TooLarge {
                cols,
                rows,
                max: MAX_CELLS,
            });
        }
        Ok(Self {
            origin_m: [x0, y0],
            cell_m,
            cols,
            rows,
        })
    }

    /// The smallest grid covering every finite point of the clouds, aligned to the cell size.
    pub fn around<'a>(
        clouds: impl IntoIterator<Item = &'a [[f32; 3]]>,
        cell_m: f32,
    ) -> Result<Self, GridError> {
        let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
        for c in clouds {
            for p in c.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        if lo[0] > hi[0] {
            return Err(GridError::Empty);
        }
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(GridError::CellSize(cell_m));
        }
        let x0 = (lo[0] / cell_m).floor() * cell_m;
        let y0 = (lo[1] / cell_m).floor() * cell_m;
        Self::covering(x0, y0, hi[0] + cell_m * 0.5, hi[1] + cell_m * 0.5, cell_m)
    }

    /// Cell index of a point, if inside.
    pub fn index(&self, x: f32, y: f32) -> Option<usize> {
        let i = ((x - self.origin_m[0]) / self.cell_m).floor();
        let j = ((y - self.origin_m[1]) / self.cell_m).floor();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.cols && (j as usize) < self.rows)
            .then(|| j as usize * self.cols + i as usize)
    }

    /// Area of one cell, m².
    pub fn cell_area_m2(&self) -> f64 {
        f64::from(self.cell_m) * f64::from(self.cell_m)
    }
}

/// An elevation grid.
#[derive(Debug, Clone, PartialEq)]
pub struct ElevationGrid {
    spec: GridSpec,
    cells: Vec<Cell>,
    /// Points that fell outside the grid (counted, not merged).
    pub outside: u64,
    /// Non-finite points refused.
    pub refused: u64,
}

impl ElevationGrid {
    /// An empty grid (every cell "never observed").
    pub fn new(spec: GridSpec) -> Self {
        Self {
            cells: vec![Cell::default(); spec.cols * spec.rows],
            spec,
            outside: 0,
            refused: 0,
        }
    }

    /// The layout.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Merges points (x, y, z in the grid's frame).
    pub fn insert(&mut self, pts: &[[f32; 3]]) {
        for p in pts {
            if !p.iter().all(|v| v.is_finite()) {
                self.refused += 1;
                continue;
            }
            match self.spec.index(p[0], p[1]) {
                Some(k) => self.cells[k].push(p[2]),
                None => self.outside += 1,
            }
        }
    }

    /// Forgets everything (keeps the allocation).
    pub fn clear(&mut self) {
        self.cells.fill(Cell::default());
        self.outside = 0;
        self.refused = 0;
    }

    /// Forgets one cell (row-major index): "never observed" again.
    pub fn forget(&mut self, k: usize) {
        if let Some(c) = self.cells.get_mut(k) {
            *c = Cell::default();
        }
    }

    /// All cells, row-major.
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// One cell by column and row.
    pub fn cell(&self, col: usize, row: usize) -> Option<&Cell> {
        (col < self.spec.cols && row < self.spec.rows)
            .then(|| &self.cells[row * self.spec.cols + col])
    }

    /// The surface's unit normal at a cell (column, row), from the mean heights of its
    /// observed neighbours: a central difference where both neighbours along an axis are
    /// observed, one-sided where one is, level along an axis with neither. None: the cell
    /// is outside the grid or was never observed.
    pub fn normal(&self, col: usize, row: usize) -> Option<[f32; 3]> {
        let here = self.cell(col, row).filter(|c| c.observed())?.mean_m;
        let at = |c: Option<usize>, r: Option<usize>| {
            self.cell(c?, r?).filter(|c| c.observed()).map(|c| c.mean_m)
        };
        let slope = |lo: Option<f32>, hi: Option<f32>| match (lo, hi) {
            (Some(a), Some(b)) => (b - a) / (2.0 * self.spec.cell_m),
            (Some(a), None) => (here - a) / self.spec.cell_m,
            (None, Some(b)) => (b - here) / self.spec.cell_m,
            (None, None) => 0.0,
        };
        let dx = slope(
            at(col.checked_sub(1), Some(row)),
            at(col.checked_add(1), Some(row)),
        );
        let dy = slope(
            at(Some(col), row.checked_sub(1)),
            at(Some(col), row.checked_add(1)),
        );
        let len = (dx * dx + dy * dy + 1.0).sqrt();
        Some([-dx / len, -dy / len, 1.0 / len])
    }

    /// Cells observed.
    pub fn observed(&self) -> usize {
        self.cells.iter().filter(|c| c.observed()).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// By hand: the plane z = 0.5·x has the normal (−0.5, 0, 1)/√1.25 = (−0.447, 0, 0.894),
    /// inside the grid (central differences) and at its edge (one-sided); a cell with no
    /// observed neighbour is taken as level; an unobserved cell has none.
    #[test]
    fn normal_of_a_tilted_plane() {
        let spec = GridSpec::covering(0.0, 0.0, 0.5, 0.5, 0.1).expect("spec");
        let mut g = ElevationGrid::new(spec);
        let mut pts = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                let (x, y) = (0.05 + 0.1 * i as f32, 0.05 + 0.1 * j as f32);
                pts.push([x, y, 0.5 * x]);
            }
        }
        g.insert(&pts);
        for (c, r) in [(2, 2), (0, 0), (4, 3)] {
            let n = g.normal(c, r).expect("observed");
            let want = [-0.5 / 1.25f32.sqrt(), 0.0, 1.0 / 1.25f32.sqrt()];
            for (a, b) in n.iter().zip(want) {
                assert!((a - b).abs() < 1e-4, "cell ({c}, {r}): {n:?}");
            }
        }
        let mut lone = ElevationGrid::new(spec);
        lone.insert(&[[0.25, 0.25, 3.0]]);
        assert_eq!(lone.normal(2, 2), Some([0.0, 0.0, 1.0]));
        assert_eq!(lone.normal(1, 1), None);
        assert_eq!(lone.normal(9, 9), None);
    }

    #[test]
    fn cells_keep_their_statistics() {
        let spec = GridSpec::covering(0.0, 0.0, 1.0, 1.0, 0.5).expect("spec");
        assert_eq!((spec.cols, spec.rows), (2, 2));
        let mut g = ElevationGrid::new(spec);
        g.insert(&[
            [0.1, 0.1, 1.0],
            [0.2, 0.2, 3.0],
            [0.7, 0.1, 5.0],
            [5.0, 5.0, 0.0],
            [f32::NAN, 0.0, 0.0],
        ]);
        let c = g.cell(0, 0).expect("cell");
        assert_eq!(c.count, 2);
        assert_eq!(c.mean_m, 2.0);
        assert_eq!((c.min_m, c.max_m), (1.0, 3.0));
        assert_eq!(c.variance_m2(), 2.0);
        assert_eq!(g.cell(1, 0).map(|c| c.count), Some(1));
        assert!(!g.cell(0, 1).expect("cell").observed());
        assert_eq!((g.outside, g.refused), (1, 1));
        assert_eq!(g.observed(), 2);
        assert!(g.cell(2, 0).is_none());
    }

    #[test]
    fn specs_refuse_nonsense() {
        assert_eq!(
            GridSpec::covering(0.0, 0.0, 1.0, 1.0, 0.0),
            Err(GridError::CellSize(0.0))
        );
        assert!(matches!(
            GridSpec::covering(0.0, 0.0, 1e4, 1e4, 0.001),
            Err(GridError::TooLarge { .. })
        ));
        assert_eq!(GridSpec::around([&[][..]], 0.05), Err(GridError::Empty));
        let s =
            GridSpec::around([&[[0.02f32, -0.03, 0.0], [1.0, 1.0, 0.0]][..]], 0.05).expect("spec");
        assert!(s.index(0.02, -0.03).is_some() && s.index(1.0, 1.0).is_some());
    }
}
