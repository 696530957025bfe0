# Build the Windows installer: a fresh build environment, the one-folder bundle
# dist\ledloc-<version>\, its smoke test, then Inno Setup's
# dist\ledloc-<version>-windows-x64-setup.exe.
#
#   powershell -ExecutionPolicy Bypass -File installers\windows\build.ps1
#
# Needs 64-bit Python 3.11 or newer (the py launcher, or $env:PYTHON) and Inno Setup 6.3 or
# newer (ISCC.exe in its default folder, or $env:ISCC).
$ErrorActionPreference = "Stop"
Set-Location (Join-Path $PSScriptRoot "..\..")

# runs a program and stops the build when it fails (a plain function: "-m" and "/Q" reach
# the program untouched)
function Invoke-Checked {
    $exe, $rest = $args
    & $exe @rest
    if ($LASTEXITCODE -ne 0) { throw "$exe $($rest -join ' ') failed with exit code $LASTEXITCODE" }
}

$python = if ($env:PYTHON) { $env:PYTHON } else { "py" }
$iscc = if ($env:ISCC) { $env:ISCC } else { Join-Path ${env:ProgramFiles(x86)} "Inno Setup 6\ISCC.exe" }
$venv = "build\installer-venv"
$start = Get-Date

$version = (& $python installers\bundle_config.py version).Trim()
if ($LASTEXITCODE -ne 0) { throw "could not read the version" }
$numeric = (& $python installers\bundle_config.py numeric-version).Trim()
$name = "ledloc-$version"
Write-Host "== building $name"

if (Test-Path $venv) { Remove-Item -Recurse -Force $venv }
Invoke-Checked $python -m venv $venv
$vpython = Join-Path $venv "Scripts\python.exe"
# setuptools builds in build\lib: clear it, or modules deleted from the source come back
Remove-Item -Recurse -Force build\lib -ErrorAction SilentlyContinue
Invoke-Checked $vpython -m pip install -q "pyinstaller>=6.10,<7" .
Invoke-Checked $vpython -m pip install -q --no-deps --force-reinstall .

if (Test-Path "dist\$name") { Remove-Item -Recurse -Force "dist\$name" }
Invoke-Checked $vpython -m PyInstaller --noconfirm --log-level WARN --distpath dist --workpath build\pyinstaller installers\ledloc.spec
Invoke-Checked $python installers\smoke_test.py "dist\$name"

if (-not (Test-Path $iscc)) { throw "Inno Setup's ISCC.exe is not at $iscc (set `$env:ISCC)" }
Invoke-Checked $iscc /Q "/DAppVersion=$version" "/DNumericVersion=$numeric" installers\windows\ledloc.iss

$setup = Get-Item "dist\$name-windows-x64-setup.exe"
$took = [int]((Get-Date) - $start).TotalSeconds
Write-Host ("== {0}: {1:N0} MB, built in {2} s" -f $setup.Name, ($setup.Length / 1MB), $took)
