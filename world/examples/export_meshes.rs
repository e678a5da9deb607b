//! Writes every instance of the shape library as a Wavefront OBJ file, to look at them in any mesh
//! viewer: `cargo run --release -p obm-world --example export_meshes -- OUT_DIR`.

use std::fmt::Write as _;

use obm_world::sim::shapes::ShapeLibrary;

fn main() -> std::io::Result<()> {
    let dir = std::env::args().nth(1).unwrap_or_else(|| "meshes".into());
    std::fs::create_dir_all(&dir)?;
    for shape in ShapeLibrary::standard().all() {
        let mut obj = format!("# {} ({} triangles)\n", shape.id, shape.surface.triangles.len());
        for v in &shape.surface.vertices {
            writeln!(obj, "v {} {} {}", v.x, v.y, v.z).unwrap();
        }
        for t in &shape.surface.triangles {
            writeln!(obj, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1).unwrap();
        }
        std::fs::write(format!("{dir}/{}.obj", shape.id), obj)?;
    }
    println!("wrote {} meshes to {dir}", ShapeLibrary::standard().all().len());
    Ok(())
}
