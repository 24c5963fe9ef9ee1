//! Grouping colliding sample pairs into connected regions (8-connectivity).

/// A connected region of colliding cells: its bounding index ranges on both bodies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Region {
    /// First and last sample index on the first body.
    pub a: (usize, usize),
    /// First and last sample index on the second body.
    pub b: (usize, usize),
}

/// An inclusive rectangle of cells: samples `a.0..=a.1` of the first body against
/// `b.0..=b.1` of the second, all colliding.
pub type CellRect = Region;

fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// Whether two disjoint rectangles touch in the 8-connected sense.
fn adjacent(p: &CellRect, q: &CellRect) -> bool {
    p.a.0 <= q.a.1 + 1 && q.a.0 <= p.a.1 + 1 && p.b.0 <= q.b.1 + 1 && q.b.0 <= p.b.1 + 1
}

/// Connected components (8-connectivity) of a set of colliding cell rectangles, each bounded;
/// sorted by first index. A sweep over the first index keeps only rectangles that can still
/// touch the current one, so the cost follows the regions' boundaries, not their areas.
pub fn connected_regions(rects: Vec<CellRect>) -> Vec<Region> {
    connected_region_cells(rects)
        .into_iter()
        .map(|r| r.bounds)
        .collect()
}

/// A connected region of colliding cells: its bounds and the rectangles it is made of.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RegionCells {
    /// Bounding index ranges.
    pub bounds: Region,
    /// The colliding rectangles of the region (disjoint, together every colliding cell).
    pub rects: Vec<CellRect>,
}

/// Like [`connected_regions`], keeping each region's rectangles (what
/// [`super::pieces::staircase`] covers more tightly than the bounds).
pub fn connected_region_cells(mut rects: Vec<CellRect>) -> Vec<RegionCells> {
    rects.sort_unstable_by_key(|r| (r.a.0, r.b.0));
    let mut parent: Vec<usize> = (0..rects.len()).collect();
    let mut active: Vec<usize> = Vec::new();
    for i in 0..rects.len() {
        let r = rects[i];
        active.retain(|&j| rects[j].a.1 + 1 >= r.a.0);
        for &j in &active {
            if adjacent(&rects[j], &r) {
                let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
                if ri != rj {
                    parent[ri.max(rj)] = ri.min(rj);
                }
            }
        }
        active.push(i);
    }
    let mut regions: Vec<Option<RegionCells>> = vec![None; rects.len()];
    for (i, r) in rects.iter().enumerate() {
        let root = find(&mut parent, i);
        let g = regions[root].get_or_insert_with(|| RegionCells {
            bounds: *r,
            rects: Vec::new(),
        });
        g.bounds.a = (g.bounds.a.0.min(r.a.0), g.bounds.a.1.max(r.a.1));
        g.bounds.b = (g.bounds.b.0.min(r.b.0), g.bounds.b.1.max(r.b.1));
        g.rects.push(*r);
    }
    let mut out: Vec<RegionCells> = regions.into_iter().flatten().collect();
    out.sort_by_key(|r| (r.bounds.a.0, r.bounds.b.0));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(list: &[(usize, usize)]) -> Vec<CellRect> {
        list.iter()
            .map(|&(k, l)| Region {
                a: (k, k),
                b: (l, l),
            })
            .collect()
    }

    #[test]
    fn diagonal_neighbours_join_and_gaps_split() {
        let regions = connected_regions(cells(&[(0, 0), (1, 1), (2, 2), (5, 5), (5, 6), (9, 0)]));
        assert_eq!(
            regions,
            vec![
                Region {
                    a: (0, 2),
                    b: (0, 2)
                },
                Region {
                    a: (5, 5),
                    b: (5, 6)
                },
                Region {
                    a: (9, 9),
                    b: (0, 0)
                },
            ]
        );
    }

    #[test]
    fn anti_diagonal_neighbours_join() {
        let regions = connected_regions(cells(&[(0, 3), (1, 2), (2, 1)]));
        assert_eq!(
            regions,
            vec![Region {
                a: (0, 2),
                b: (1, 3)
            }]
        );
    }

    #[test]
    fn a_long_rectangle_joins_cells_touching_its_far_end() {
        // The wide rectangle starts first; the cell touching its end must still join it.
        let mut rects = vec![Region {
            a: (0, 20),
            b: (0, 0),
        }];
        rects.extend(cells(&[(21, 1), (5, 9)]));
        let regions = connected_regions(rects);
        assert_eq!(
            regions,
            vec![
                Region {
                    a: (0, 21),
                    b: (0, 1)
                },
                Region {
                    a: (5, 5),
                    b: (9, 9)
                }
            ]
        );
    }
}
