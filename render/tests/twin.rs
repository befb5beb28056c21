//! Renders of the twin: the robot drawn where the simulator says it is, and frames that change
//! when it moves.

use quaid_render::{BACKGROUND, Camera, GRID, PLATFORM, Renderer, Scene, rgb8};
use quaid_robot::Link;
use quaid_sim::report::run_script;
use quaid_sim::scripted::Script;
use quaid_sim::{Twin, TwinConfig};

fn twin() -> Twin {
    Twin::from_config(TwinConfig::from_toml_str("[platform]\nstart_m = [0.5, -0.3]\nstart_yaw_rad = 0.7", "<test>", ".".into()).unwrap()).unwrap()
}

fn scene(twin: &Twin) -> Scene {
    let mut scene = Scene::new();
    scene.platform([3.5, 2.5]);
    scene.body(&twin.body().expect("the twin knows its body"));
    scene
}

#[test]
fn the_robot_is_drawn_where_the_twin_says_it_is() {
    let r = Renderer::new(480, 360).unwrap_or_else(|e| panic!("{e}"));
    let twin = twin();
    let camera = Camera::TopDown { centre: [0.0, 0.0], half_extent: [1.85, 1.35] };
    let img = r.render(&scene(&twin), &camera).unwrap();
    let ground = [rgb8(PLATFORM), rgb8(GRID), rgb8(BACKGROUND)];
    let robot: Vec<[u32; 2]> = (0..img.height).flat_map(|y| (0..img.width).map(move |x| [x, y])).filter(|&[x, y]| !ground.contains(&img.pixel(x, y))).collect();
    // 0.20 m × 0.11 m of body seen from above at ≈ 130 px/m: a few hundred pixels.
    assert!((200..1500).contains(&robot.len()), "{} robot pixels", robot.len());
    let n = robot.len() as f32;
    let centroid = [robot.iter().map(|p| p[0] as f32).sum::<f32>() / n, robot.iter().map(|p| p[1] as f32).sum::<f32>() / n];
    let truth = twin.truth().position_m;
    let expected = camera.project(truth, img.width, img.height).unwrap();
    let off = (centroid[0] - expected[0]).hypot(centroid[1] - expected[1]);
    assert!(off < 4.0, "robot drawn at {centroid:?} px, the twin says {expected:?} px ({truth:?} m)");
    // Its long axis follows the twin's yaw (0.7 rad): the pixels' principal direction.
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in &robot {
        let (dx, dy) = (p[0] as f32 - centroid[0], -(p[1] as f32 - centroid[1]));
        (sxx, syy, sxy) = (sxx + dx * dx, syy + dy * dy, sxy + dx * dy);
    }
    let axis = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    assert!((axis - 0.7).abs() < 0.15, "long axis at {axis} rad");
}

#[test]
fn a_frame_changes_when_the_robot_moves_and_not_otherwise() {
    let r = Renderer::new(320, 240).unwrap_or_else(|e| panic!("{e}"));
    let mut twin = twin();
    let camera = Camera::follow(twin.truth().position_m, 0.8);
    let first = r.render(&scene(&twin), &camera).unwrap();
    assert_eq!(r.render(&scene(&twin), &camera).unwrap(), first, "the same scene renders the same picture");
    let gait = twin.config().gait.clone();
    let script = Script::walk(&gait, &twin.robot().config).unwrap();
    run_script(&mut twin, &script, 2.0, |_| {});
    let later = r.render(&scene(&twin), &camera).unwrap();
    let changed = first.rgba.chunks(4).zip(later.rgba.chunks(4)).filter(|(a, b)| a != b).count();
    assert!(changed > 500, "only {changed} pixels changed after 2 s of walking");
}
