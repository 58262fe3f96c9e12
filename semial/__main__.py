from semial.cli import main

main()
