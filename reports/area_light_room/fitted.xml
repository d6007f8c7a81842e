<?xml version="1.0" encoding="utf-8"?>
<!-- area_light_room.xml with fitted materials replaced by phongval_phong (classic): plastic, walls -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="8" />
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="70" />
        <transform name="to_world">
            <lookat origin="0, 2, 2.9" target="0, 1, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160" />
            <integer name="height" value="120" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="twosided" id="walls">
        <bsdf type="phongval_phong">
            <rgb name="k_d" value="0.19576018780078516, 0.19541695476566032, 0.19408886951630794" />
            <rgb name="k_s" value="0.003452228258054858, 0.005015076979873843, 0.009714207269893669" />
            <float name="n" value="6.141441566639636" />
            <string name="variant" value="classic" />
        </bsdf>
    </bsdf>
    <shape type="cube" id="room">
        <transform name="to_world">
            <scale x="3" y="2" z="3" />
            <translate y="2" />
        </transform>
        <ref id="walls" />
    </shape>
    <bsdf type="phongval_phong" id="plastic">
        <rgb name="k_d" value="0.07215253413779951, 0.0963672407892628, 0.16886576488000313" />
        <rgb name="k_s" value="0.12285549739835734, 0.1274344075658407, 0.14141521875244462" />
        <float name="n" value="12.608024043235938" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 0.8, 0" />
        <float name="radius" value="0.8" />
        <ref id="plastic" />
    </shape>
    <shape type="rectangle" id="ceiling_light">
        <transform name="to_world">
            <rotate x="1" angle="90" />
            <scale value="0.5" />
            <translate y="3.95" />
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="15, 15, 15" />
        </emitter>
    </shape>
</scene>
