from hfrecon.cli import main

main()
