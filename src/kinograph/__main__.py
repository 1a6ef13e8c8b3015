from kinograph.cli import main

main()
