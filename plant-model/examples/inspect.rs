//! Prints the derived design of a catalog problem (a quick look for developers).
use plant_model::{Design, catalog};
fn main() {
    let name = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "paper-example".into());
    let spec = catalog::get(&name).expect("catalog name");
    let t = std::time::Instant::now();
    let d = Design::new(spec).expect("design");
    println!("design in {:?}", t.elapsed());
    println!("K = {}", d.k);
    println!("residual = {:e}", d.dare_residual);
    println!("M_x = {} M_u = {}", d.m_x, d.m_u);
    let ts = d.terminal.as_ref().unwrap();
    println!(
        "terminal rows {} index {}",
        ts.rows(),
        ts.determinedness_index
    );
    let sl = ts.slice(&d.origin().theta).unwrap().remove_redundant(1e-9);
    println!("slice rows {}", sl.rows());
    if sl.dim() == 2 {
        println!("{:?}", sl.vertices_2d(1e-7));
    }
}
