//! `eval.png`: one panel per task, one bar per method (mean, with the 95% CI as a whisker),
//! each panel scaled to its largest mean + CI.

use std::path::Path;

use anyhow::Context;
use image::{Rgb, RgbImage};

use super::{Cell, EvalTask, Method};
use coi_runtime::draw;

const MIN_PANEL_W: u32 = 300;
const PANEL_H: u32 = 240;
const BAR_W: u32 = 28;
const TOP: u32 = 24;
const BOTTOM: u32 = 30;
const BAR_GAP: u32 = 10;
const COLORS: [[u8; 3]; 10] = [
    [90, 90, 90],
    [46, 139, 87],
    [65, 105, 225],
    [218, 165, 32],
    [199, 21, 133],
    [100, 149, 237],
    [178, 34, 34],
    [148, 103, 189],
    [23, 190, 207],
    [188, 189, 34],
];
// One colour per method, so no two rows of the legend look alike.
const _: () = assert!(COLORS.len() >= Method::ALL.len());

/// A task's panel: wide enough for a bar per method.
fn panel_w(methods: usize) -> u32 {
    (24 + methods as u32 * (BAR_W + BAR_GAP)).max(MIN_PANEL_W)
}

/// The left edge of method `mi`'s bar in task `ti`'s panel.
fn bar_x(ti: usize, mi: usize, methods: usize) -> u32 {
    ti as u32 * panel_w(methods) + 16 + mi as u32 * (BAR_W + BAR_GAP)
}

/// Writes the chart of `cells` to `path`.
pub fn chart(
    cells: &[Cell],
    tasks: &[EvalTask],
    methods: &[Method],
    path: &Path,
) -> anyhow::Result<()> {
    let legend_h = 14 * methods.len() as u32 + 10;
    let panel = panel_w(methods.len());
    let mut img = RgbImage::from_pixel(
        panel * tasks.len() as u32,
        PANEL_H + legend_h,
        Rgb([255, 255, 255]),
    );
    let black = Rgb([0, 0, 0]);
    for (ti, task) in tasks.iter().enumerate() {
        let x0 = ti as u32 * panel;
        draw::text(&mut img, x0 + 8, 6, task.name(), black, 36);
        let of_task: Vec<&Cell> = cells.iter().filter(|c| c.task == *task).collect();
        let top = of_task
            .iter()
            .map(|c| c.mean + if c.ci95.is_finite() { c.ci95 } else { 0.0 })
            .fold(0.0f64, f64::max)
            .max(1e-9);
        let plot_h = (PANEL_H - TOP - BOTTOM) as f64;
        let base = PANEL_H - BOTTOM;
        draw::fill(&mut img, x0 + 8, base, panel - 16, 1, black);
        for (mi, method) in methods.iter().enumerate() {
            let Some(c) = of_task.iter().find(|c| c.method == *method) else {
                continue;
            };
            let bx = bar_x(ti, mi, methods.len());
            let h = (c.mean / top * plot_h).round().max(0.0) as u32;
            draw::fill(
                &mut img,
                bx,
                base - h,
                BAR_W,
                h,
                Rgb(COLORS[mi % COLORS.len()]),
            );
            if c.ci95.is_finite() {
                let lo = ((c.mean - c.ci95).max(0.0) / top * plot_h) as u32;
                let hi = ((c.mean + c.ci95) / top * plot_h) as u32;
                draw::fill(
                    &mut img,
                    bx + BAR_W / 2,
                    base - hi,
                    1,
                    hi - lo.min(hi) + 1,
                    black,
                );
            }
            // Four characters fit under a bar: 991, 46.6.
            let label = if c.mean >= 99.95 {
                format!("{:.0}", c.mean)
            } else {
                format!("{:.1}", c.mean)
            };
            draw::text(&mut img, bx, base + 6, &label, black, 4);
        }
    }
    for (mi, method) in methods.iter().enumerate() {
        let y = PANEL_H + 4 + mi as u32 * 14;
        draw::fill(&mut img, 10, y, 10, 10, Rgb(COLORS[mi % COLORS.len()]));
        draw::text(&mut img, 26, y + 1, method.name(), black, 40);
    }
    img.save(path)
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_methods_bar_and_label_stay_inside_its_tasks_panel() {
        for n in [1, 7, Method::ALL.len()] {
            for ti in 0..5 {
                let last = bar_x(ti, n - 1, n);
                assert!(bar_x(ti, 0, n) >= ti as u32 * panel_w(n), "{n} methods");
                // The label under a bar is 4 characters of 8 px.
                let right = last + BAR_W.max(4 * 8);
                assert!(
                    right <= (ti as u32 + 1) * panel_w(n),
                    "{n} methods, task {ti}"
                );
            }
        }
    }
}
