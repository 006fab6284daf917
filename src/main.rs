fn main() {
    println!("nimbus");
}
