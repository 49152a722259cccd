//! Long per-label and per-region listings in reports, kept to a screenful: a label map with
//! thousands of labels (an intensity image read as one, a parcellation of every vertex) printed
//! a line for each.

/// At most this many lines are listed; the rest are summed on one line.
pub const MAX_LISTED: usize = 30;

/// The lines of `items` (each with its weight: voxels, tetrahedra, volume), all of them where
/// there are at most [`MAX_LISTED`], else the [`MAX_LISTED`] heaviest in their given order and
/// one line for the rest: how many and their total weight, in `unit`. Each line starts with a
/// newline and two spaces.
pub(crate) fn capped_lines(items: &[(f64, String)], unit: &str) -> String {
    let mut keep = vec![true; items.len()];
    if items.len() > MAX_LISTED {
        let mut order: Vec<usize> = (0..items.len()).collect();
        order.sort_by(|&a, &b| items[b].0.total_cmp(&items[a].0).then(a.cmp(&b)));
        keep.iter_mut().for_each(|k| *k = false);
        order[..MAX_LISTED].iter().for_each(|&i| keep[i] = true);
    }
    let mut s = String::new();
    for (item, _) in items.iter().zip(&keep).filter(|(_, k)| **k) {
        s += "\n  ";
        s += &item.1;
    }
    let rest: Vec<f64> = items.iter().zip(&keep).filter(|(_, k)| !**k).map(|(i, _)| i.0).collect();
    if !rest.is_empty() {
        // Counts (voxels, tetrahedra) as whole numbers, volumes to a tenth.
        let total: f64 = rest.iter().sum();
        let total = if rest.iter().all(|w| w.fract() == 0.0) { format!("{total}") } else { format!("{total:.1}") };
        s += &format!(
            "\n  ... and {} more ({total} {unit} in all): {} in all, the {MAX_LISTED} largest listed",
            rest.len(),
            items.len()
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_list_is_whole_and_a_long_one_keeps_its_largest_in_order() {
        let few: Vec<(f64, String)> = (0..3).map(|i| (i as f64, format!("{i}"))).collect();
        assert_eq!(capped_lines(&few, "voxels"), "\n  0\n  1\n  2");
        // 100 items weighing their index: 70..99 are kept, in order; 0..69 summed.
        let many: Vec<(f64, String)> = (0..100).map(|i| (i as f64, format!("{i}"))).collect();
        let s = capped_lines(&many, "voxels");
        let lines: Vec<&str> = s.lines().skip(1).collect();
        assert_eq!(lines.len(), MAX_LISTED + 1);
        assert_eq!(lines[0], "  70");
        assert_eq!(lines[MAX_LISTED - 1], "  99");
        assert_eq!(lines[MAX_LISTED], "  ... and 70 more (2415 voxels in all): 100 in all, the 30 largest listed");
        let volumes: Vec<(f64, String)> = (0..40).map(|i| (f64::from(i) + 0.25, format!("{i}"))).collect();
        let s = capped_lines(&volumes, "mm^3");
        assert!(s.ends_with("  ... and 10 more (47.5 mm^3 in all): 40 in all, the 30 largest listed"), "{s}");
    }
}
